"""The README's main command, shortened: scripts/demo_live.py on the shipped bundle (1 episode per omega,
150 steps): both episodes printed, omega switched through the topic, the PNG and the MCAP written."""
import json
import os
import subprocess
import sys

from mcap_ros2.reader import read_ros2_messages

from conftest import REPO
from ros_graph import fresh_domain_id


def test_demo_switches_omega_live_plots_and_records(tmp_path):
    png, mcap = tmp_path / "live.png", tmp_path / "demo.mcap"
    env = {**os.environ, "ROS_DOMAIN_ID": str(fresh_domain_id())}
    proc = subprocess.run([sys.executable, str(REPO / "scripts/demo_live.py"), str(REPO / "bundles/HalfCheetah-2x3"),
                           "1", "150", str(png), str(mcap)], env=env, capture_output=True, text=True, timeout=180,
                          start_new_session=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    episodes = [l for l in lines if l.startswith("episode ")]
    assert len(episodes) == 2 and "omega [0.9, 0.1]" in episodes[0] and "omega [0.1, 0.9]" in episodes[1]
    assert any("published omega (0.1, 0.9)" in l for l in lines)
    assert png.stat().st_size > 10_000
    summaries = [json.loads(m.ros_msg.data) for m in read_ros2_messages(str(mcap), topics=["/moma/episode"])]
    assert [s["preference"] for s in summaries] == [[0.9, 0.1], [0.1, 0.9]]
    prefs = [list(m.ros_msg.data) for m in read_ros2_messages(str(mcap), topics=["/moma/preference"])]
    assert len(prefs) >= 1 and abs(prefs[-1][0] - 0.1) < 1e-6  # the runtime switch is in the recording
