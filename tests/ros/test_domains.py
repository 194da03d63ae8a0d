"""ros_graph.fresh_domain_id, the one place ROS tests get their ROS_DOMAIN_ID: never a domain where another graph
runs (another session's tests, another engineer's stack on the same host)."""
import os
import signal
import subprocess

import pytest

import ros_graph
from ros_graph import PY, domain_is_free, fresh_domain_id

NODE = "import rclpy; rclpy.init(); rclpy.spin(rclpy.create_node('someone_elses_node'))"


@pytest.fixture
def busy_domain():
    """A domain with someone else's node on it (a process of its own, reaped by pid)."""
    domain_id = fresh_domain_id()
    proc = subprocess.Popen([PY, "-c", NODE], env={**os.environ, "ROS_DOMAIN_ID": str(domain_id)},
                            start_new_session=True)
    try:
        assert not domain_is_free(domain_id, wait=60), "the other node was never discovered"
        yield domain_id
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


def test_fresh_domain_id_skips_a_domain_with_another_graph(busy_domain, monkeypatch):
    monkeypatch.setattr(ros_graph, "DOMAIN_PROBE_S", 30.0)  # discovery on a loaded machine can take seconds
    free = next(d for d in ros_graph.DOMAINS if d != busy_domain)
    monkeypatch.setattr(ros_graph, "_handed_out", {})
    monkeypatch.setattr(ros_graph, "DOMAINS", [busy_domain])
    with pytest.raises(RuntimeError, match="no free ROS domain"):
        fresh_domain_id()
    monkeypatch.setattr(ros_graph, "_handed_out", {})
    monkeypatch.setattr(ros_graph, "DOMAINS", [busy_domain, free])
    assert fresh_domain_id() == free


def test_fresh_domain_id_hands_out_every_domain_before_it_reuses_the_least_recent(monkeypatch):
    """The suite has more ROS tests than domains (the full run ran out at its 516th test when each was handed out
    once): every domain first, then the one handed out longest ago, each probed free again."""
    monkeypatch.setattr(ros_graph, "DOMAIN_PROBE_S", 0.1)
    monkeypatch.setattr(ros_graph, "_handed_out", {})
    monkeypatch.setattr(ros_graph, "DOMAINS", range(1, 5))
    first = [fresh_domain_id() for _ in range(4)]
    assert sorted(first) == [1, 2, 3, 4]
    assert [fresh_domain_id() for _ in range(6)] == first + first[:2]


def test_ros_tests_discover_on_this_host_only():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert ros_graph.Processes(fresh_domain_id(), None).env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
