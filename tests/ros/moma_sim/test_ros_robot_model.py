"""The robot model on the graph, and namespaces that isolate: each stack's URDF (robot_description, latched) has a
TF path from every link to its `world`; two stacks started with `moma-stack up --namespace` have complete,
disjoint TF trees under their frame prefixes, no stamp going backwards within either, and a /clock subscriber
sees one monotone clock when one stack publishes it (--no-clock on the other)."""
import io
import threading
from collections import defaultdict

import yourdfpy

from conftest import BIN

STACKS = {"/robot1": [], "/robot2": ["--frame-prefix", "r2/", "--no-clock"]}  # robot1: the default, robot1/
PREFIX = {"/robot1": "robot1/", "/robot2": "r2/"}
TF_MESSAGES = 60  # per stack, at 40 steps/s (realtime x2): ~1.5 s of stepping


class TfRecorder:
    """/tf, /tf_static, /clock and each namespace's robot_description, recorded in arrival order."""

    def __init__(self, node, namespaces):
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String
        from tf2_msgs.msg import TFMessage
        from moma_common import graph
        self.lock = threading.Lock()
        self.dynamic, self.static, self.clock, self.urdf = [], [], [], {}
        keep = lambda into: lambda m: self._add(into, m)
        node.create_subscription(TFMessage, "/tf", keep(self.dynamic), graph.TF)
        node.create_subscription(TFMessage, "/tf_static", keep(self.static), graph.TF_STATIC)
        node.create_subscription(Clock, "/clock", lambda m: self._add(self.clock, graph.stamp_to_ns(m.clock)), 100)
        for ns in namespaces:
            node.create_subscription(String, graph.topic(ns, "robot_description"),
                                     lambda m, ns=ns: self._set(ns, m.data), graph.LATCHED)
        self.stamp = graph.stamp_to_ns

    def _add(self, into, m):
        with self.lock:
            into.append(m)

    def _set(self, ns, text):
        with self.lock:
            self.urdf[ns] = text

    def edges(self):
        """{(parent, child)} of every transform received, static and dynamic."""
        with self.lock:
            return {(t.header.frame_id, t.child_frame_id) for m in self.static + self.dynamic for t in m.transforms}

    def has_static(self, prefix):
        with self.lock:
            return any(m.transforms[0].header.frame_id.startswith(prefix) for m in self.static)

    def count(self, prefix):
        with self.lock:
            return sum(m.transforms[0].header.frame_id.startswith(prefix) for m in self.dynamic)


def path_to_world(frame, parent_of, world):
    seen = [frame]
    while frame != world and frame in parent_of and len(seen) < 100:
        frame = parent_of[frame]
        seen.append(frame)
    return seen


def check_tree(rec, edges, prefix, urdf_text):
    """Every link of the URDF, odom and base_link reach `prefix`world through edges whose frames all carry
    `prefix`; one parent per frame. Returns the tree's edges."""
    mine = sorted(e for e in edges if e[1].startswith(prefix))
    assert all(p.startswith(prefix) for p, _ in mine), mine
    parent_of = {}
    for parent, child in mine:
        assert parent_of.setdefault(child, parent) == parent, f"{child} has two parents"
    urdf = yourdfpy.URDF.load(io.StringIO(urdf_text), build_scene_graph=True, load_meshes=False)
    assert urdf.base_link == "base_link"
    for link in ["odom", *urdf.link_map]:
        chain = path_to_world(prefix + link, parent_of, prefix + "world")
        assert chain[-1] == prefix + "world", f"no TF path from {prefix + link} to {prefix}world: {chain}"
    return mine


def test_one_stack_tree_reaches_every_link_from_world(ros, actor_and_bundle):
    """A stack in the default namespace: frames without a prefix, robot_description and /tf_static received by a
    subscriber that joined after they were published (latched), the tree complete."""
    procs, lis = ros
    _, path = actor_and_bundle
    rec = TfRecorder(lis.node, [])
    # realtime: TF moves once the agents answer (the sim never steps without them)
    procs.start("stack", [str(BIN / "moma-stack"), "up", str(path), "--mode", "realtime",
                          "--max-episode-steps", "100000"])
    lis.wait_for(lambda: rec.count("") >= 5, 60, "the sim's /tf")
    late = TfRecorder(lis.node, ["/moma"])  # joins after the sim published its URDF and static transforms
    lis.wait_for(lambda: "/moma" in late.urdf and late.static, 20, "robot_description and /tf_static (latched)")
    tree = check_tree(rec, rec.edges() | late.edges(), "", late.urdf["/moma"])
    print("TF tree of one stack (/moma):", *(f"  {p} -> {c}" for p, c in tree), sep="\n")
    assert ("world", "odom") in tree and ("odom", "base_link") in tree and ("base_link", "torso") in tree


def test_two_stacks_have_disjoint_complete_trees_and_one_monotone_clock(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    rec = TfRecorder(lis.node, STACKS)
    for ns, flags in STACKS.items():
        # realtime: each stack steps at the control rate once its agents answer (a sim never steps without them)
        procs.start(f"stack_{ns.strip('/')}", [str(BIN / "moma-stack"), "up", str(path),
                                   "--namespace", ns, "--mode", "realtime", "--realtime-factor", "2",
                                   "--max-episode-steps", "100000", *flags])
    for ns, prefix in PREFIX.items():
        lis.wait_for(lambda: rec.count(prefix) >= TF_MESSAGES and rec.has_static(prefix) and ns in rec.urdf, 120,
                     f"{ns}'s TF, static TF and robot_description")
    assert lis.node.count_publishers("/clock") == 1  # /robot2 was started with --no-clock

    edges = rec.edges()
    trees = {ns: check_tree(rec, edges, prefix, rec.urdf[ns]) for ns, prefix in PREFIX.items()}
    frames = {ns: {f for e in tree for f in e} for ns, tree in trees.items()}
    assert not frames["/robot1"] & frames["/robot2"]
    assert set(edges) == set(trees["/robot1"]) | set(trees["/robot2"])  # nothing else on /tf
    print("TF trees of two stacks side by side:")
    for a, b in zip(*trees.values()):
        print(f"  {a[0] + ' -> ' + a[1]:<36} {b[0]} -> {b[1]}")

    # within each tree every child's stamps only go forward (one sim per tree)
    with rec.lock:
        dynamic, clock = list(rec.dynamic), list(rec.clock)
    stamps = defaultdict(list)
    for m in dynamic:
        for t in m.transforms:
            stamps[t.child_frame_id].append(rec.stamp(t.header.stamp))
    backward = {child: sum(b < a for a, b in zip(s, s[1:])) for child, s in stamps.items()}
    assert not any(backward.values()), backward
    assert all(len(s) >= TF_MESSAGES for s in stamps.values())
    assert len(clock) >= TF_MESSAGES and all(a <= b for a, b in zip(clock, clock[1:])), \
        f"{sum(b < a for a, b in zip(clock, clock[1:]))} of {len(clock)} /clock messages went backwards"
