"""Draw a visualization_msgs/MarkerArray of the sim's geoms as a side view (x-z plane), the way a viewer would
show it: `python scripts/draw_markers.py --out media/markers.png [--namespace /moma]` takes the next message
from a running stack (`--mcap FILE` reads the first one from a moma-record file instead)."""
from __future__ import annotations

import argparse
import sys

import numpy as np


def quat_to_matrix(w, x, y, z) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def outline(marker) -> np.ndarray:
    """The shape's silhouette in the x-z plane: corners of its box / cylinder side, or a circle."""
    p, o, s = marker.pose.position, marker.pose.orientation, marker.scale
    centre = np.array([p.x, p.y, p.z])
    R = quat_to_matrix(o.w, o.x, o.y, o.z)
    if marker.type == 2:  # SPHERE: a circle of its x radius
        t = np.linspace(0, 2 * np.pi, 40)
        return np.stack([p.x + s.x / 2 * np.cos(t), p.z + s.z / 2 * np.sin(t)], 1)
    hx, hy, hz = s.x / 2, s.y / 2, s.z / 2
    corners = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    world = centre + corners @ R.T
    xz = world[:, [0, 2]]
    from scipy.spatial import ConvexHull
    hull = ConvexHull(xz) if np.ptp(xz[:, 1]) > 1e-6 and np.ptp(xz[:, 0]) > 1e-6 else None
    return xz[hull.vertices] if hull is not None else xz[[0, -1]]


def draw(msg, out: str) -> None:
    from moma_ac.util.plotting import pyplot, save
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.2), dpi=120)
    body = [m for m in msg.markers if m.scale.x < 5]  # the floor is drawn as the ground line
    xs = [m.pose.position.x for m in body]
    for m in body:
        pts = outline(m)
        ax.fill(pts[:, 0], pts[:, 1], color=(m.color.r, m.color.g, m.color.b), alpha=0.85, lw=0)
    ax.axhline(0.0, color="0.4", lw=1)
    ax.set_xlim(min(xs) - 1.0, max(xs) + 1.0)
    ax.set_ylim(-0.2, 1.6)
    ax.set_aspect("equal")
    frame = msg.markers[0].header.frame_id
    ax.set_xlabel(f"x in {frame} (m)")
    ax.set_ylabel("z (m)")
    stamp = msg.markers[0].header.stamp
    ax.set_title(f"the sim's MarkerArray ({len(msg.markers)} markers, frame {frame}, t = "
                 f"{stamp.sec + stamp.nanosec * 1e-9:.2f} s)", fontsize=9)
    save(fig, out)


def from_topic(namespace: str, timeout: float):
    import rclpy
    from visualization_msgs.msg import MarkerArray
    from moma_common import graph
    rclpy.init()
    node = rclpy.create_node("moma_draw_markers")
    got = []
    node.create_subscription(MarkerArray, graph.topic(namespace, "markers"), got.append, 10)
    import time
    end = time.monotonic() + timeout
    while not got and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    return got[0] if got else None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", required=True)
    p.add_argument("--namespace", default="/moma")
    p.add_argument("--mcap", help="read the first MarkerArray of this moma-record file")
    p.add_argument("--timeout", type=float, default=30.0)
    a = p.parse_args(argv)
    if a.mcap:
        from mcap_ros2.reader import read_ros2_messages
        msg = next((m.ros_msg for m in read_ros2_messages(a.mcap, topics=[f"{a.namespace}/markers"])), None)
    else:
        msg = from_topic(a.namespace, a.timeout)
    if msg is None:
        print(f"draw_markers: error: no MarkerArray on {a.namespace}/markers", file=sys.stderr)
        return 1
    draw(msg, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
