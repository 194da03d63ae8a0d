"""Demo: the ROS stack on a bundle (lockstep, one process per agent), omega switched at runtime through
the preference topic; prints each episode's vector return and plots the live episodes on the bundle's
offline Pareto front; optionally records every topic to an MCAP file.
    python scripts/demo_live.py BUNDLE EPISODES_PER_OMEGA STEPS PNG [MCAP]"""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float32MultiArray, String
from std_srvs.srv import SetBool

from moma_ac.deploy import bundle as bundles
from moma_ac.util.plotting import plot_front
from moma_common import graph

path, per_omega, steps, png = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
mcap = sys.argv[5] if len(sys.argv) > 5 else None
manifest = bundles.read_manifest(path)
omegas = [(0.9, 0.1), (0.1, 0.9)]
env = dict(os.environ)  # the stack, the recorder and this node share the user's ROS environment (ROS defaults if unset)
recorder = None
if mcap:  # started first, so it subscribes before the first step
    recorder = subprocess.Popen([sys.executable, "-m", "moma_bringup.record", "--out", mcap], env=env)
stack = subprocess.Popen([sys.executable, "-m", "moma_bringup.stack", "up", "--task", manifest["task_id"],
                          path, "--episodes", str(per_omega * len(omegas)), "--max-episode-steps", str(steps),
                          "--omega", *map(str, omegas[0]), "--paused"], env=env, stdout=subprocess.DEVNULL)
rclpy.init()
node = rclpy.create_node("moma_demo")
pref = node.create_publisher(Float32MultiArray, graph.preference_topic("/moma"), graph.LATCHED)
inbox, live, labels = [], [], []
node.create_subscription(String, graph.topic("/moma", "episode"), lambda m: inbox.append(json.loads(m.data)), graph.EPISODES)
ex = SingleThreadedExecutor()
ex.add_node(node)


def unpause_once_connected(timeout: float = 60.0) -> None:
    """The stack starts paused: step only once this node hears the sim's episodes and the sim hears this
    node's omega (else a fast machine runs episode 0 before discovery, and the switch lands too late)."""
    client = node.create_client(SetBool, graph.topic("/moma", "sim/pause"))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and stack.poll() is None:
        ex.spin_once(timeout_sec=0.1)
        if node.count_publishers(graph.topic("/moma", "episode")) < 1 or pref.get_subscription_count() < 1 \
                or not client.service_is_ready():
            continue
        answer = client.call_async(SetBool.Request(data=False))
        ex.spin_until_future_complete(answer, timeout_sec=2.0)  # a response right after discovery can be lost: ask again
        if answer.done() and answer.result().success:
            return
    raise SystemExit(f"demo: the stack did not come up within {timeout:g} s (stack exit code {stack.poll()})")


try:
    unpause_once_connected()
    while len(live) < per_omega * len(omegas) and (stack.poll() is None or inbox):
        ex.spin_once(timeout_sec=0.1)
        while inbox:
            e = inbox.pop(0)
            omega = e["preference"] or list(omegas[0])
            live.append(e["return"])
            labels.append(f"omega=({omega[0]:.1f},{omega[1]:.1f})")
            print(f"episode {e['episode']}: omega {omega}  return {[round(x, 1) for x in e['return']]}"
                  f"  ({manifest['objectives'][0]}, {manifest['objectives'][1]})", flush=True)
            if len(live) == per_omega:
                pref.publish(Float32MultiArray(data=list(omegas[1])))
                print(f"--> published omega {omegas[1]} on {graph.preference_topic('/moma')}", flush=True)
finally:
    stack.wait(timeout=60)
    if recorder is not None:
        recorder.send_signal(signal.SIGINT)  # it drains what is in flight, then finishes the file
        recorder.wait(timeout=30)
    node.destroy_node()
    rclpy.try_shutdown()
front = np.array(manifest.get("front") or live)
offline = front
metrics_file = os.path.join(path, "metrics.json")
if os.path.isfile(metrics_file):  # the bundle's own evaluation: every omega's mean return
    offline = np.array(json.load(open(metrics_file))["returns"])
scale = 1000 / steps  # offline returns are over 1000-step episodes; scale the live ones for the plot
plot_front(offline, front, manifest["objectives"], png, title=f"{manifest['task_id']}: live ROS episodes (x{scale:g}) on the offline front",
           live=np.array(live) * scale, live_labels=labels)
print(f"plot: {png}")
sys.exit(stack.returncode)
