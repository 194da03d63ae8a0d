"""The README's newcomer sequence, as a user types it: `moma-stack up` in one shell, `moma-pref` in a second
one, neither with any ROS variable exported (the test removes them from its own environment). Omega must
reach both agents; a tool that reaches nobody must fail and say where it looked. ROS's defaults (domain 0,
discovery SUBNET) would meet any other graph on this host: both shells run in a network namespace of the
test's own (loopback only), where those defaults reach nothing else."""
import os
import re
import signal
import subprocess
import time
import uuid

import pytest

from conftest import REPO

BIN = REPO / ".venv" / "bin"
ROS_VARS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")


def plain_shell_env() -> dict:
    """A new shell's environment: what the README's setup gives (the venv on PATH), no ROS variables."""
    env = {k: v for k, v in os.environ.items() if k not in ROS_VARS}
    env["PATH"] = f"{BIN}:{env.get('PATH', '')}"
    return env


@pytest.fixture
def own_network():
    """`ip netns exec NAME`: a fresh network namespace with only loopback (multicast on, for SUBNET discovery)."""
    name = f"moma_user_{uuid.uuid4().hex[:6]}"
    made = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if made.returncode != 0:
        if os.environ.get("CI") == "true":  # CI runs as root with the capability: losing it is a failure
            pytest.fail(f"ip netns refused under CI=true: {made.stderr.strip()}")
        pytest.skip(f"ip netns refused here: {made.stderr.strip()}")
    try:
        for cmd in (["ip", "-n", name, "link", "set", "lo", "up"], ["ip", "-n", name, "link", "set", "lo", "multicast", "on"]):
            r = subprocess.run(cmd, capture_output=True, text=True)
            assert r.returncode == 0, f"{' '.join(cmd)}: {r.stderr}"
        yield ["ip", "netns", "exec", name]
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


def wait_for_text(path, needles, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        text = path.read_text()
        if all(n in text for n in needles):
            return text
        time.sleep(0.1)
    raise AssertionError(f"not in {path.name} within {timeout} s: {needles}\n--- last lines:\n"
                         + "\n".join(path.read_text().splitlines()[-20:]))


def test_omega_from_a_second_shell_reaches_every_agent_with_the_stacks_defaults(tmp_path, own_network):
    env = plain_shell_env()
    log = tmp_path / "stack.log"
    with open(log, "w") as out:  # shell 1
        stack = subprocess.Popen([*own_network, "moma-stack", "up", "--task", "HalfCheetah-2x3",
                                  str(REPO / "bundles" / "HalfCheetah-2x3"), "--mode", "lockstep",
                                  "--max-episode-steps", "1000000"], env=env, stdout=out, stderr=subprocess.STDOUT,
                                 cwd=tmp_path, start_new_session=True)
    try:
        text = wait_for_text(log, ["[agent_0]", "[agent_1]", "ROS_DOMAIN_ID=0"], 60)
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET" in text  # ROS's defaults, printed for the user
        pref = subprocess.run([*own_network, "moma-pref", "0.8", "0.2", "--wait", "30"], env=env, cwd=tmp_path,
                              capture_output=True, text=True, timeout=90)  # shell 2
        assert pref.returncode == 0, pref.stdout + pref.stderr
        assert "-> 1 subscriber(s)" in pref.stdout  # omega's owner, the sim, which hands it to every agent
        switched = [f"[moma.agent_{i}_policy]: preference now [0.8, 0.2]" for i in range(2)]  # each agent's own log line
        wait_for_text(log, switched, 30)
        # a tool on another domain reaches nobody: it fails and names where it looked
        other = {**env, "ROS_DOMAIN_ID": "117"}
        miss = subprocess.run([*own_network, "moma-pref", "0.5", "0.5", "--wait", "2"], env=other, cwd=tmp_path,
                              capture_output=True, text=True, timeout=60)
        assert miss.returncode == 1, miss.stdout + miss.stderr
        assert "ROS_DOMAIN_ID=117" in miss.stderr and "/moma/preference" in miss.stderr and "expected 1" in miss.stderr
    finally:
        if stack.poll() is None:
            os.killpg(stack.pid, signal.SIGINT)
        try:
            stack.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(stack.pid, signal.SIGKILL)
            stack.wait(timeout=10)
        for pid in re.findall(r"\[stack\] started \S+ \(pid (\d+)\)", log.read_text()):  # the nodes, by pid
            try:
                os.killpg(int(pid), signal.SIGKILL)
            except ProcessLookupError:
                pass
