"""moma-record: record a running MOMA stack's topics to an MCAP file.

The file is laid out as rosbag2's MCAP storage writes it (schema encoding ros2msg with the full message
definition, message encoding cdr, the serialized bytes as they came off the wire), so standard ROS 2
tools (`ros2 bag info/play`, Foxglove, mcap-ros2-support) read it. Topics under the namespace, /clock and
/diagnostics are subscribed as they appear. Written to OUT.partial and renamed to OUT when the recording
ends cleanly (duration reached, Ctrl-C or SIGTERM); a killed recorder leaves the .partial with what it got.

    moma-record --out runs/demo/demo.mcap [--namespace /moma] [--duration 30]
"""
from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import time
from pathlib import Path

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from moma_common import graph

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80
RECORD_DEPTH = 10_000


def _msg_file(pkg: str, name: str) -> Path:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    for prefix in prefixes:
        path = Path(prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    raise FileNotFoundError(f"no definition of {pkg}/msg/{name} under {prefixes}")


def _field_types(text: str, pkg: str) -> list[str]:
    """Non-primitive field types of a .msg text, as pkg/Type."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        base = re.sub(r"(\[.*\]|<=\d+)$", "", line.split()[0])  # int32[3], string<=10, T[] -> the element type
        if base in PRIMITIVES:  # constants (NAME=value) are always primitive
            continue
        out.append(base if "/" in base else f"{pkg}/{base}")
    return [t.replace("/msg/", "/") for t in out]


def message_definition(type_name: str) -> str:
    """rosbag2's ros2msg schema text: the type's .msg, then each dependency once (depth first) after an
    80-'=' separator and 'MSG: pkg/Type'."""
    pkg, _, name = type_name.partition("/msg/")
    root = _msg_file(pkg, name).read_text()
    parts, seen = [root], set()

    def visit(text: str, owner_pkg: str) -> None:
        for dep in _field_types(text, owner_pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dname = dep.split("/")
            body = _msg_file(dpkg, dname).read_text()
            parts.append(f"{SEPARATOR}\nMSG: {dep}\n{body}")
            visit(body, dpkg)

    visit(root, pkg)
    return "\n".join(p.rstrip("\n") for p in parts) + "\n"


def _duration(d) -> dict:
    sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def offered_qos_profiles(endpoints) -> str:
    """rosbag2's `offered_qos_profiles` channel metadata (MCAP ros2 profile, rosbag2 metadata version 9 as in
    Jazzy): a YAML list with each publisher's offered QoS, so `ros2 bag play` offers the same QoS again (a
    latched topic stays latched on replay)."""
    import yaml

    name = lambda policy: policy.name.lower()  # the rmw strings: keep_last, reliable, transient_local, ...
    profiles = [{"history": name(q.history), "depth": int(q.depth), "reliability": name(q.reliability),
                 "durability": name(q.durability), "deadline": _duration(q.deadline),
                 "lifespan": _duration(q.lifespan), "liveliness": name(q.liveliness),
                 "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
                 "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}
                for q in (e.qos_profile for e in endpoints)]
    return yaml.safe_dump(profiles, sort_keys=False)


def _qos_for(publishers) -> QoSProfile:
    """What the publishers offer, as rosbag2 adapts to it: reliable if every publisher is (a reliable reader matches
    no best-effort writer: realtime observations and actions are best effort), transient_local if every one is (so
    latched values published before we joined arrive); with a deep queue: a recorder that falls behind for a
    moment must not drop the oldest messages."""
    offered = [e.qos_profile for e in publishers]
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder:
    def __init__(self, node, out: Path, namespace: str):
        from mcap.writer import CompressionType, Writer

        self.node, self.namespace, self.out = node, namespace, out
        self.partial = out.with_name(out.name + ".partial")
        out.parent.mkdir(parents=True, exist_ok=True)
        self.stream = open(self.partial, "wb")
        self.writer = Writer(self.stream, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2", library="moma-record")
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._subs = []

    def wanted(self, topic: str) -> bool:
        prefix = graph.topic(self.namespace, "")
        return topic.startswith(prefix) or topic in ("/clock", "/diagnostics")

    def discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.channels or not self.wanted(topic) or len(types) != 1:
                continue
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers:  # only subscribers so far: recorded once a publisher offers its QoS
                continue
            type_name = types[0]
            pkg, _, name = type_name.partition("/msg/")
            try:
                msg_type = getattr(importlib.import_module(f"{pkg}.msg"), name)
                schema = self.schemas.get(type_name) or self.writer.register_schema(
                    name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
            except (ImportError, AttributeError, OSError) as e:  # a type this environment cannot describe
                self.channels[topic] = -1
                self.node.get_logger().warn(f"not recording {topic} ({type_name}): {e}")
                continue
            self.schemas[type_name] = schema
            qos = offered_qos_profiles(publishers)
            channel = self.writer.register_channel(topic=topic, message_encoding="cdr",
                                                   schema_id=self.schemas[type_name],
                                                   metadata={"offered_qos_profiles": qos})
            self.channels[topic], self.counts[topic] = channel, 0
            self._subs.append(self.node.create_subscription(
                msg_type, topic, lambda data, t=topic: self.write(t, data), _qos_for(publishers), raw=True))

    def write(self, topic: str, data: bytes) -> None:  # data: the serialized CDR bytes as received
        now = time.time_ns()
        self.writer.add_message(channel_id=self.channels[topic], log_time=now, publish_time=now, data=data,
                                sequence=self.counts[topic])
        self.counts[topic] += 1

    def finish(self) -> None:
        self.writer.finish()
        self.stream.close()
        os.replace(self.partial, self.out)


def drain(executor, recorder, quiet_s: float = 0.3, limit_s: float = 2.0) -> None:
    """Keep taking messages still in flight when told to stop, until none came for quiet_s (at most limit_s)."""
    t0 = quiet_since = time.monotonic()
    seen = sum(recorder.counts.values())
    while time.monotonic() - t0 < limit_s and time.monotonic() - quiet_since < quiet_s:
        executor.spin_once(timeout_sec=0.05)
        if sum(recorder.counts.values()) != seen:
            seen, quiet_since = sum(recorder.counts.values()), time.monotonic()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-record", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="MCAP file to write")
    p.add_argument("--namespace", default=graph.DEFAULT_NAMESPACE, help="ROS namespace of the stack (moma-stack up --namespace)")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to record (0 = until Ctrl-C / SIGTERM)")
    args = p.parse_args(argv)
    out = Path(args.out)
    if args.duration < 0 or out.suffix != ".mcap":
        print("moma-record: error: --out must end in .mcap and --duration must be >= 0", file=sys.stderr)
        return 2
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):  # our handlers, not rclpy's: the context stays up to drain
        signal.signal(sig, lambda *_: stop.append(True))
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("moma_record")
    try:
        recorder = Recorder(node, out, args.namespace)
    except OSError as e:
        print(f"moma-record: error: cannot write {out}: {e.strerror or e}", file=sys.stderr)
        return 2
    # SingleThreadedExecutor: the recorder creates subscriptions as topics appear, and the
    # EventsExecutor of this rclpy missed messages of subscriptions created after spinning started
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    node.create_timer(0.2, recorder.discover)
    end = time.monotonic() + args.duration if args.duration else float("inf")
    try:
        while not stop and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        drain(executor, recorder)
    finally:
        recorder.finish()
        node.destroy_node()
        rclpy.try_shutdown()
    total = sum(recorder.counts.values())
    print(f"recorded {total} messages on {len(recorder.counts)} topics to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
