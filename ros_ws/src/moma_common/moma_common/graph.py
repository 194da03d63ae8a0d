"""Topic names and QoS of the MOMA graph (DESIGN.md, "ROS graph"), in one place for every node."""
from __future__ import annotations

import json

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DEFAULT_NAMESPACE = "/moma"
RELATIVE = ""  # namespace argument of the name helpers below: a relative name (see `topic`)
# node names inside the namespace: /moma/sim, /moma/agent_<i>_policy. The agents stay in the stack's
# namespace (not /moma/agent_<i>/policy) so that their relative names reach the shared topics
# (active_preference, policy_bundle) without remaps.
SIM_NODE = "sim"


def policy_node_name(agent: int) -> str:
    return f"agent_{agent}_policy"


def status_name(node, part: str = "") -> str:
    """/diagnostics status name: the node's fully qualified name (+ /part), unique across stacks on one domain."""
    return node.get_fully_qualified_name() + (f"/{part}" if part else "")

# observation / action / reward: reliable, volatile; depth absorbs bursts without blocking. 100, not 10: a
# reliable reader that falls behind (a recorder on a loaded machine) is resent what it missed from the writer's
# history, and the lockstep stack steps hundreds of times a second: with 10 a 13-answer gap was lost for good
LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
# realtime control (observations and actions), as control stacks run it: best effort, depth 1. Only the newest
# sample matters, and a retransmitted one would arrive after its tick (a best-effort writer matches only
# best-effort readers; a best-effort reader matches writers of both kinds)
CONTROL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE)
CONTROL_QOS = ("best_effort", "reliable")  # the control_qos parameter's values ('' = the mode's)


def control_reliability(mode: str, choice: str = "") -> str:
    """The observations' and actions' reliability: `choice` if given, else the mode's: reliable in lockstep (every
    answer counts, the run is deterministic), best_effort in realtime. ValueError for anything else."""
    if choice and choice not in CONTROL_QOS:
        raise ValueError(f"control_qos must be {' or '.join(CONTROL_QOS)} ('' = the mode's), got {choice!r}")
    return choice or ("reliable" if mode == "lockstep" else "best_effort")


def control_profile(reliability: str, depth: int = 1) -> QoSProfile:
    """The observation / action QoS: volatile, keep-last `depth`; best_effort or reliable (`reliable` with
    depth LOCKSTEP.depth is LOCKSTEP)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, durability=DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT)
# preference / policy_bundle: the last value is kept for late-joining nodes
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# the owner's (sim's) subscription to `preference`: best effort and volatile, so that every publisher matches,
# reliable or best effort, volatile or transient_local (`ros2 topic pub` and rqt publish reliable volatile, a
# control stack best effort, moma-pref latched). A sample can then be lost (e.g. sent before this reader matched
# its writer): moma-pref sends a request again, with its id, until the verdict comes (the sim judges an id once)
PREFERENCE_IN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                           durability=DurabilityPolicy.VOLATILE)
# the owner's verdicts on preference requests: reliable, the last 10 kept (transient_local) for readers that join
# late; a tool waiting for its own verdict matches by request id (preference_request)
VERDICTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# episode summaries: reliable like LOCKSTEP, and the last 100 kept for monitors that join late (a volatile
# subscriber still matches; it just gets no history)
EPISODES = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def topic(namespace: str, name: str) -> str:
    """`name` under `namespace` (absolute, for tools outside the graph), or relative when `namespace` is
    RELATIVE: the nodes use relative names, resolved in their own ROS namespace (`-r __ns:=/robot2`, launch's
    `namespace=`), so that one remap moves a whole stack."""
    if namespace == RELATIVE:
        return name
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


def observation_topic(namespace: str, agent: int) -> str:
    return topic(namespace, f"agent_{agent}/observation")


def action_topic(namespace: str, agent: int) -> str:
    return topic(namespace, f"agent_{agent}/action")


def preference_topic(namespace: str) -> str:
    return topic(namespace, "preference")


def active_preference_topic(namespace: str) -> str:
    """The owner's validated omega, latched: what the agents act with."""
    return topic(namespace, "active_preference")


def preference_verdict_topic(namespace: str) -> str:
    """The owner's (sim's) verdict on every preference request (std_msgs/String, JSON, VERDICTS): see `verdict`."""
    return topic(namespace, "preference_verdict")


def preference_request(values, request_id: str = ""):
    """A preference request (std_msgs/Float32MultiArray) on `preference`; `request_id` travels as the label of its
    layout's one dimension and comes back in the owner's verdict, so a tool knows which verdict answers it."""
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout

    data = [float(x) for x in values]
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=request_id, size=len(data), stride=len(data))]) \
        if request_id else MultiArrayLayout()
    return Float32MultiArray(layout=layout, data=data)


def request_id(msg) -> str:
    """The request id of a preference message (preference_request's), '' for one without (ros2 topic pub, rqt)."""
    dims = msg.layout.dim
    return dims[0].label if len(dims) == 1 else ""


def verdict(request, accepted: bool, reason: str, active, source: str, request_id: str = ""):
    """The owner's verdict on one preference request, as published on preference_verdict (std_msgs/String, JSON):
    {"id": the request's id ('' if it had none), "source": topic / parameter / startup, "request": the values asked
    for, "accepted": bool, "reason": why it was refused ('' if accepted), "active": the omega in force after it}."""
    from std_msgs.msg import String

    import math

    asked = [float(x) if math.isfinite(float(x)) else str(float(x)) for x in request]  # NaN/inf as text: valid JSON
    return String(data=json.dumps({"id": request_id, "source": source, "request": asked,
                                   "accepted": bool(accepted), "reason": reason, "active": [float(x) for x in active]}))


def bundle_topic(namespace: str) -> str:
    return topic(namespace, "policy_bundle")


def weights_topic(namespace: str, agent: int) -> str:
    """Agent i's own policy weights (moma_interfaces/PolicyWeights), latched: only agent i subscribes."""
    return topic(namespace, f"agent_{agent}/policy_weights")


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def ros_environment(env=None) -> str:
    """Where a process's DDS participant lives: the domain and discovery settings it will use (from the
    environment, else ROS 2 Jazzy's defaults), as one line for messages."""
    import os

    env = os.environ if env is None else env
    domain = env.get("ROS_DOMAIN_ID") or "0"
    rng = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "SUBNET"
    peers = env.get("ROS_STATIC_PEERS")
    return f"ROS_DOMAIN_ID={domain} ROS_AUTOMATIC_DISCOVERY_RANGE={rng}" + (f" ROS_STATIC_PEERS={peers}" if peers else "")


def no_subscriber_message(prog: str, topic_name: str, expect: int, count: int, wait: float) -> str:
    return (f"{prog}: error: {count} subscriber(s) on {topic_name} after {wait:g} s, expected {expect}; looked on "
            f"{ros_environment()}. Is the stack running with another ROS_DOMAIN_ID / discovery range, or another "
            f"--namespace?")


def publish_latched(msg_type, topic_name: str, msg, expect: int = 1, wait: float = 5.0) -> tuple[int, bool]:
    """One-shot CLI publish on a LATCHED topic: wait (bounded) for `expect` subscribers, publish, wait
    for their acknowledgements. Returns (matched subscribers, all acknowledged)."""
    return publish_latched_each(msg_type, [(topic_name, msg)], expect, wait)[0]


def publish_latched_each(msg_type, items, expect: int = 1, wait: float = 5.0) -> list[tuple[int, bool]]:
    """`publish_latched` of several (topic, message) pairs at once: every publisher waits for its `expect`
    subscribers, then all publish together (one agent's weights per topic arrive at nearly the same time)."""
    import time

    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions

    # the caller's signal handlers, not rclpy's (they shut the context down under the waiting loop: RCLError)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("moma_cli_publisher")
    try:
        pubs = [node.create_publisher(msg_type, topic_name, LATCHED) for topic_name, _ in items]
        deadline = time.monotonic() + wait
        while any(p.get_subscription_count() < expect for p in pubs) and time.monotonic() < deadline:
            time.sleep(0.05)  # a CLI waiting for discovery: there is no executor to block
        for pub, (_, msg) in zip(pubs, items):
            pub.publish(msg)
        return [(p.get_subscription_count(), p.wait_for_all_acked(Duration(seconds=max(0.1, deadline - time.monotonic()))))
                for p in pubs]
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# frames (REP 105): `world` is MuJoCo's world frame, the ground truth; `odom` is fixed to it by the identity (a
# simulator's odometry does not drift: the sim publishes world -> odom on /tf_static), then odom -> base_link
WORLD_FRAME = "world"
ODOM_FRAME = "odom"
# /tf and /tf_static as tf2_ros's broadcasters offer them: /tf reliable depth 100, /tf_static latched
TF = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.VOLATILE)
TF_STATIC = LATCHED


def frame_prefix(namespace: str) -> str:
    """The TF frame prefix of a stack in `namespace`: '' in the default namespace (/moma), else the namespace
    without its leading slash and with a trailing one (/robot2 -> robot2/), so that stacks side by side on one
    /tf have disjoint trees."""
    ns = namespace.strip("/")
    return "" if not ns or "/" + ns == DEFAULT_NAMESPACE else ns + "/"


def marker(k: int, shape, frame_id: str = WORLD_FRAME):
    """A visualization_msgs/Marker for a moma_ac.deploy.scene.Shape (pose filled in per step by the sim)."""
    from visualization_msgs.msg import Marker

    kind = {"box": Marker.CUBE, "sphere": Marker.SPHERE, "cylinder": Marker.CYLINDER}[shape.kind]
    m = Marker(ns="moma_geoms", id=k, type=kind, action=Marker.ADD)
    m.header.frame_id = frame_id
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in shape.scale)
    m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in shape.rgba)
    m.text = shape.name
    return m


def transform(parent: str, child: str, xyz=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0)):
    """A geometry_msgs/TransformStamped parent -> child (quat as w, x, y, z); stamp left to the publisher."""
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = parent, child
    set_transform(t, xyz, quat)
    return t


def set_transform(t, xyz, quat) -> None:
    """Fill a TransformStamped's translation and rotation (w, x, y, z) in place (the sim's per-step refill)."""
    tr, r = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in xyz)
    r.w, r.x, r.y, r.z = (float(v) for v in quat)
