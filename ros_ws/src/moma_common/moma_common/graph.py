"""Topic names and QoS of the MOMA graph (DESIGN.md, "ROS graph"), in one place for every node."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DEFAULT_NAMESPACE = "/moma"

# observation / action / reward / episode: reliable, volatile; depth absorbs bursts without blocking
LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
# preference / policy_bundle: the last value is kept for late-joining nodes
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def topic(namespace: str, name: str) -> str:
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


def observation_topic(namespace: str, agent: int) -> str:
    return topic(namespace, f"agent_{agent}/observation")


def action_topic(namespace: str, agent: int) -> str:
    return topic(namespace, f"agent_{agent}/action")


def preference_topic(namespace: str) -> str:
    return topic(namespace, "preference")


def bundle_topic(namespace: str) -> str:
    return topic(namespace, "policy_bundle")


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
