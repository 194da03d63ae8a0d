"""The robot visible without a URDF: the sim's MarkerArray (frame odom), TF odom -> torso and joint_states match MuJoCo's state of
the same episode replayed offline, and scripts/draw_markers.py draws a received MarkerArray."""
import subprocess
import sys
import threading

import numpy as np
import torch

from conftest import REPO
from ros_graph import policy_cmd, sim_cmd

TASK, SEED, STEPS, OMEGA = "HalfCheetah-2x3", 4, 30, [0.7, 0.3]


def offline_states(bundle_path):
    """Per step k (stamp k * dt): the scene poses and qpos of the state the sim publishes before stepping."""
    from moma_ac.deploy import bundle, scene
    from moma_ac.core import testbed
    torch.set_num_threads(1)
    policy = bundle.team_policy(bundle.load_team(bundle_path), per_message=True)
    env = testbed.make(TASK, max_episode_steps=STEPS)
    sc = scene.for_env(env)
    obs = env.reset_arrays(seed=SEED).astype(np.float32)
    out = []
    for _ in range(STEPS):
        pos, quat = sc.poses()
        out.append((pos.copy(), quat.copy(), env.raw_state()[0].copy(), *sc.root_pose()))
        obs, _, term, trunc = env.step_arrays(policy(obs[None], np.array([OMEGA], dtype=np.float32))[0])
        obs = obs.astype(np.float32)
    return out, env.spec.control_dt, sc


def test_markers_and_joint_states_match_mujoco(ros, actor_and_bundle, tmp_path):
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray
    procs, lis = ros
    _, path = actor_and_bundle
    got, lock = {"markers": [], "joints": [], "tf": []}, threading.Lock()
    keep = lambda key: lambda m: (lock.acquire(), got[key].append(m), lock.release())
    lis.node.create_subscription(MarkerArray, "/moma/markers", keep("markers"), 100)
    lis.node.create_subscription(JointState, "/moma/joint_states", keep("joints"), 100)
    lis.node.create_subscription(TFMessage, "/tf", keep("tf"), 100)
    # the sim first, and its topics matched before the agents let it step (a 30-step episode takes well under a
    # second); it keeps running (episodes=0) so nothing is lost to its exit: episode 0 is stamps 0..STEPS-1
    procs.start("sim", sim_cmd(seed=SEED, episodes=0, max_episode_steps=STEPS, preference=OMEGA, markers_hz=0.0))
    lis.wait_for(lambda: all(lis.node.count_publishers(t) >= 1 for t in ("/moma/markers", "/moma/joint_states", "/tf")),
                 30, "the sim's visual topics")
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i, initial_preference=OMEGA))
    lis.wait_for(lambda: len(lis.episodes) >= 1, 60, "one episode")
    states, dt, sc = offline_states(path)
    first = lambda msgs, stamp: [m for m in msgs if round((lambda t: t.sec + t.nanosec * 1e-9)(stamp(m)) / dt) < STEPS]
    with lock:
        markers = first(got["markers"], lambda m: m.markers[0].header.stamp)
        joints = first(got["joints"], lambda m: m.header.stamp)
        tfs = first(got["tf"], lambda m: m.transforms[0].header.stamp)
    # the sim publishes these at full lockstep speed with a depth of 10: a listener slowed by a loaded machine
    # may miss some (KEEP_LAST replaces them; 9 of 30 arrived once beside two training runs); every one received
    # is checked below, and at least a sixth of the episode must arrive for the checks to mean something
    assert min(len(markers), len(joints), len(tfs)) >= STEPS // 6, (len(markers), len(joints), len(tfs))
    for msg in markers:
        m0 = msg.markers[0]
        k = round((m0.header.stamp.sec + m0.header.stamp.nanosec * 1e-9) / dt)
        pos, quat = states[k][:2]
        assert [m.text for m in msg.markers] == [s.name for s in sc.shapes]
        assert {m.header.frame_id for m in msg.markers} == {"odom"}
        got_pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msg.markers])
        got_q = np.array([[m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z]
                          for m in msg.markers])
        np.testing.assert_allclose(got_pos, pos, atol=1e-9)
        np.testing.assert_allclose(got_q, quat, atol=1e-9)
    names = list(joints[0].name)
    assert {"rootx", "rootz", "rooty", "bthigh", "ffoot"} <= set(names)
    from moma_ac.core import testbed
    qpos_adr, _ = testbed.make(TASK).joint_addresses()
    for msg in joints:
        k = round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) / dt)
        np.testing.assert_allclose(msg.position, states[k][2][[qpos_adr[n] for n in names]], atol=1e-9)

    # odom -> torso (REP-105), with the markers
    for msg in tfs:
        (t,) = msg.transforms
        assert (t.header.frame_id, t.child_frame_id) == ("odom", "torso")
        k = round((t.header.stamp.sec + t.header.stamp.nanosec * 1e-9) / dt)
        xyz, wxyz = states[k][3:]
        np.testing.assert_allclose([t.transform.translation.x, t.transform.translation.y, t.transform.translation.z], xyz,
                                   atol=1e-9)
        r = t.transform.rotation
        np.testing.assert_allclose([r.w, r.x, r.y, r.z], wxyz, atol=1e-9)

    png = tmp_path / "markers.png"
    sys.path.insert(0, str(REPO / "scripts"))
    import draw_markers
    draw_markers.draw(markers[-1], str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
