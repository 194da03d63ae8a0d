"""Demo: run the ROS stack on a bundle (lockstep), switch omega at runtime through the preference topic,
print each episode's vector return. Usage: python scripts/demo_live.py BUNDLE TASK EPISODES_PER_OMEGA STEPS"""
import json
import os
import subprocess
import sys
import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float32MultiArray, String

from moma_common import graph

bundle, task, per_omega, steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
omegas = [(0.9, 0.1), (0.1, 0.9)]
env = {**os.environ, "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "42"), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
stack = subprocess.Popen([sys.executable, "-m", "moma_bringup.stack", "up", "--task", task, "--bundle", bundle,
                          "--episodes", str(per_omega * len(omegas)), "--max-episode-steps", str(steps),
                          "--preference", *map(str, omegas[0])], env=env, stdout=subprocess.DEVNULL)
rclpy.init(domain_id=int(env["ROS_DOMAIN_ID"]))
node = rclpy.create_node("moma_demo")
pref = node.create_publisher(Float32MultiArray, graph.preference_topic("/moma"), graph.LATCHED)
episodes = []
node.create_subscription(String, graph.topic("/moma", "episode"), lambda m: episodes.append(json.loads(m.data)), graph.LOCKSTEP)
ex = SingleThreadedExecutor()
ex.add_node(node)
switched = False
try:
    while stack.poll() is None or len(episodes) < per_omega * len(omegas):
        ex.spin_once(timeout_sec=0.1)
        while episodes:
            e = episodes.pop(0)
            print(f"episode {e['episode']}: omega {e['preference'] or list(omegas[0])}  return {[round(x, 1) for x in e['return']]}", flush=True)
            if e["episode"] == per_omega - 1 and not switched:
                pref.publish(Float32MultiArray(data=list(omegas[1])))
                print(f"--> published omega {omegas[1]} on {graph.preference_topic('/moma')}", flush=True)
                switched = True
        if stack.poll() is not None and not episodes:
            break
finally:
    stack.wait(timeout=30)
    node.destroy_node()
    rclpy.try_shutdown()
sys.exit(stack.returncode)
