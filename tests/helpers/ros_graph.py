"""Helpers for ROS graph tests: real processes on a private ROS_DOMAIN_ID, an in-test listener node,
and reaping of every child process by pid."""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections import defaultdict
from pathlib import Path

from moma_bringup.stack import ros_args  # the launcher's own argument builder
from moma_common import graph

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
_rng = random.Random(os.getpid() ^ int(time.time() * 1e6))


DOMAINS = range(1, 102)  # ROS_DOMAIN_IDs whose DDS ports are safe on Linux (ROS 2's docs), ROS's default 0 left out
DOMAIN_PROBE_S = 1.0  # how long a domain must show no other node before a test takes it
_handed_out: dict[int, int] = {}  # domain -> when this session last handed it out (a counter)


def fresh_domain_id() -> int:
    """The ROS_DOMAIN_ID for one test (every ROS test gets its domain here): one on which no node is discovered
    within DOMAIN_PROBE_S (another session's graph, another engineer's stack, a test before whose processes are
    not all gone), so a test never meets a graph it did not start. Domains this session has not handed out come
    first, then the least recently handed out (the suite has more ROS tests than domains; each test reaps its
    processes, which the probe then confirms). The tests discover on LOCALHOST only (tests/conftest.py)."""
    fresh = [d for d in DOMAINS if d not in _handed_out]
    _rng.shuffle(fresh)
    for domain_id in fresh + sorted(_handed_out, key=_handed_out.get):
        if domain_id not in DOMAINS:
            continue
        _handed_out[domain_id] = len(_handed_out) and max(_handed_out.values()) + 1
        if domain_is_free(domain_id):
            return domain_id
    raise RuntimeError(f"no free ROS domain in {min(DOMAINS)}-{max(DOMAINS)}: another node on every one")


def domain_is_free(domain_id: int, wait: float | None = None) -> bool:
    """No other ROS node is discovered on this domain within `wait` s (DOMAIN_PROBE_S)."""
    import rclpy
    wait = DOMAIN_PROBE_S if wait is None else wait
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        probe = rclpy.create_node("moma_test_domain_probe", context=ctx)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            if any(name != probe.get_name() for name, _ in probe.get_node_names_and_namespaces()):
                return False
            time.sleep(0.05)  # polling the graph until the deadline: discovery has no "nobody there" event
        return True
    finally:
        ctx.try_shutdown()


def sim_cmd(**params) -> list[str]:
    return [PY, "-m", "moma_sim.sim_node", *ros_args(params)]


def policy_cmd(bundle, agent: int, **params) -> list[str]:
    return [PY, "-m", "moma_agents.policy_node",
            *ros_args({"bundle": str(bundle), "agent": agent, **params}, graph.policy_node_name(agent))]


class Processes:
    """Starts processes with the test's ROS environment; `close()` reaps every one of them by pid."""

    def __init__(self, domain_id: int, log_dir: Path):
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                    "PYTHONUNBUFFERED": "1"}
        self.log_dir, self.procs = log_dir, {}

    def start(self, name: str, cmd: list[str], prefix: list[str] | None = None) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "w")
        p = subprocess.Popen([*(prefix or []), *cmd], env=self.env, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text()

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + 5
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
        assert all(p.poll() is not None for p in self.procs.values())


class Listener:
    """In-test node: records episodes, actions (stamp, omega key, control) and diagnostics."""

    def __init__(self, domain_id: int, n_agents: int, namespace: str = "/moma", control_qos: str = "reliable"):
        """control_qos: the actions' reliability to read with; best_effort matches agents of either kind (a
        realtime stack's agents publish best effort: a reliable reader matches none of them)."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from moma_interfaces.msg import AgentAction
        from std_msgs.msg import Float32MultiArray, String
        from moma_common import graph
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        # a recorder must see every answer, re-asked steps' too: LOCKSTEP's depth of 10 dropped answers while
        # this thread was starved on a loaded CI machine (an agent's second answer to a step went missing)
        RECORD_ALL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000, reliability=ReliabilityPolicy.RELIABLE
                                if control_qos == "reliable" else ReliabilityPolicy.BEST_EFFORT)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("moma_test_listener", context=self.ctx)
        self.episodes, self.actions, self.diag, self.levels = [], defaultdict(list), {}, {}
        # /diagnostics is shared by every stack on the domain: keep this namespace's statuses, keyed by the
        # name inside it ("sim", "sim/agent_0", "agent_0_policy")
        self.prefix = graph.topic(namespace, "")
        self.cond = threading.Condition()
        self.node.create_subscription(String, graph.topic(namespace, "episode"), self._on_episode, graph.EPISODES)
        for i in range(n_agents):
            self.node.create_subscription(AgentAction, graph.action_topic(namespace, i),
                                          lambda m, i=i: self._on_action(i, m), RECORD_ALL)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.verdicts = []  # the sim's verdicts on preference requests (graph.verdict's JSON, decoded)
        self.node.create_subscription(String, graph.preference_verdict_topic(namespace),
                                      lambda m: self._notify(lambda: self.verdicts.append(json.loads(m.data))),
                                      graph.VERDICTS)
        self.pref_pub = self.node.create_publisher(Float32MultiArray, graph.preference_topic(namespace), graph.LATCHED)
        self.active_pub = self.node.create_publisher(Float32MultiArray, graph.active_preference_topic(namespace),
                                                     graph.LATCHED)  # as the owner (the sim) would, for agent-only tests
        # what `ros2 topic pub`, rqt and Foxglove publish with: volatile
        self.volatile_pref_pub = self.node.create_publisher(Float32MultiArray, graph.preference_topic(namespace),
                                                            graph.PREFERENCE_IN)
        self.bundle_pub = self.node.create_publisher(String, graph.bundle_topic(namespace), graph.LATCHED)
        self.Float32MultiArray, self.String, self.graph = Float32MultiArray, String, graph
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.running and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _notify(self, fn):
        with self.cond:
            fn()
            self.cond.notify_all()

    def _on_episode(self, m):
        self._notify(lambda: self.episodes.append(json.loads(m.data)))

    def _on_action(self, i, m):
        stamp = self.graph.stamp_to_ns(m.header.stamp)
        # (stamp, the omega it acted with as moma_ac.deploy.joint_state.preference_key, control)
        self._notify(lambda: self.actions[i].append((stamp, tuple(m.preference), list(m.control))))

    def _on_diag(self, m):
        def store():
            for s in m.status:
                if not s.name.startswith(self.prefix):
                    continue
                name = s.name[len(self.prefix):]
                self.diag[name] = {k.key: k.value for k in s.values}
                self.levels[name] = int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level)
        self._notify(store)

    def wait_for(self, predicate, timeout: float, what: str):
        """Until predicate() holds. Woken by every message recorded, and at least every 50 ms: a predicate on
        the graph (count_subscribers) or on a service's future changes without a message (a bare
        cond.wait_for slept the whole timeout there: 30 s of the lossy test waiting for the relay)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout}s waiting for {what}")
                self.cond.wait(min(left, 0.05))

    def call(self, srv_type, service: str, request, attempts: int = 4):
        """A service call, asked again when no answer comes: Fast DDS drops a response whose reader it has not
        matched yet ("failed to send response (timeout)"), which happens to calls made right after discovery.
        Only for idempotent requests (get, describe, set to a value, pause)."""
        client = self.node.create_client(srv_type, service)
        assert client.wait_for_service(timeout_sec=20), f"no service {service}"
        for _ in range(attempts):
            fut = client.call_async(request)
            try:
                self.wait_for(lambda: fut.done(), 5, f"{service}'s answer")
                return fut.result()
            except AssertionError:
                client.remove_pending_request(fut)
        raise AssertionError(f"no answer from {service} after {attempts} calls")

    def lifecycle_state(self, node: str) -> str:
        from lifecycle_msgs.srv import GetState
        return self.call(GetState, f"{node}/get_state", GetState.Request()).current_state.label

    def change_state(self, node: str, label: str, timeout: float = 30.0) -> bool:
        """One lifecycle transition (not idempotent: asked once, after a get_state has warmed the service's
        reply path); True when the node reports success."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        self.lifecycle_state(node)
        client = self.node.create_client(ChangeState, f"{node}/change_state")
        assert client.wait_for_service(timeout_sec=20), f"no service {node}/change_state"
        fut = client.call_async(ChangeState.Request(transition=Transition(label=label)))
        self.wait_for(lambda: fut.done(), timeout, f"{node}'s answer to {label}")
        return fut.result().success

    def _matched(self, pub, what: str, timeout: float = 30.0):
        """Wait (bounded) until `pub` has a subscriber: the owner's `preference` subscription is volatile, so a
        message published before discovery matched it is lost (moma-pref waits the same way: --expect)."""
        self.wait_for(lambda: pub.get_subscription_count() > 0, timeout, f"a subscriber of {what}")

    def publish_preference(self, values, timeout: float = 30.0):
        """Ask the sim for omega as moma-pref does: a request with an id, sent again every 0.5 s until the sim's
        verdict on that id (accepted or refused) comes; the sim reads `preference` best effort, so one sample can be
        lost (e.g. before its reader matched this writer), and it judges an id once."""
        self._matched(self.pref_pub, "preference")
        rid = f"moma-test/{uuid.uuid4().hex[:12]}"
        msg = self.graph.preference_request([float(v) for v in values], rid)
        judged = lambda: any(v.get("id") == rid for v in self.verdicts)
        deadline = time.monotonic() + timeout
        while not judged():
            assert time.monotonic() < deadline, f"no verdict on preference request {values} within {timeout} s"
            self.pref_pub.publish(msg)
            with self.cond:
                self.cond.wait_for(judged, timeout=0.5)

    def publish_active_preference(self, values):
        self.active_pub.publish(self.Float32MultiArray(data=[float(v) for v in values]))

    def publish_volatile_preference(self, values):
        self._matched(self.volatile_pref_pub, "preference (volatile)")
        self.volatile_pref_pub.publish(self.Float32MultiArray(data=[float(v) for v in values]))

    def publish_bundle(self, path):
        self.bundle_pub.publish(self.String(data=str(path)))

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()
        self.ctx.try_shutdown()


class SimRounds:
    """Every /diagnostics status of /moma/sim, in order (one a second): the tests' clock in diagnostics rounds."""

    def __init__(self, lis):
        from diagnostic_msgs.msg import DiagnosticArray
        self.rounds, self.lock = [], threading.Lock()
        lis.node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, 100)

    def on_diag(self, m):
        with self.lock:
            self.rounds += [{kv.key: kv.value for kv in s.values} for s in m.status if s.name == "/moma/sim"]

    def since(self, k):
        with self.lock:
            return list(self.rounds[k:])

    def count(self, predicate):
        with self.lock:
            return sum(1 for r in self.rounds if predicate(r))
