"""What a viewer shows of the sim: its MarkerArray (frame world), TF of every link (world -> odom -> base_link ->
links), joint_states (position, velocity, effort = gear x control) and the URDF on robot_description match MuJoCo's
state of the same episode replayed offline: the URDF's forward kinematics at the published joint positions give
MuJoCo's link poses. scripts/draw_markers.py draws a received MarkerArray."""
import io
import sys
import threading

import mujoco
import numpy as np
import torch
import yourdfpy

from conftest import REPO
from ros_graph import policy_cmd, sim_cmd

TASK, SEED, STEPS, OMEGA = "HalfCheetah-2x3", 4, 30, [0.7, 0.3]


def homogeneous(pos, quat) -> np.ndarray:
    T, R = np.eye(4), np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    T[:3, :3], T[:3, 3] = R.reshape(3, 3), pos
    return T


def poses_in_world(parent_of: dict) -> dict:
    """{frame: 4x4 pose in `world`} from {child: (parent, 4x4 parent -> child)}: each frame's chain up to world."""
    def pose(frame):
        if frame == "world":
            return np.eye(4)
        parent, T = parent_of[frame]
        return pose(parent) @ T
    return {frame: pose(frame) for frame in parent_of}


def offline_states(bundle_path):
    """Per step k (stamp k * dt), of the state the sim publishes before stepping: the scene poses, qpos, MuJoCo's
    pose of every body's link frame (the joint's anchor, xanchor, in the body's orientation; the root body's
    origin) and the torques applied in the step before (gear x the team's action)."""
    from moma_ac.deploy import bundle, scene
    from moma_ac.core import testbed
    torch.set_num_threads(1)
    policy = bundle.team_policy(bundle.load_team(bundle_path), per_message=True)
    env = testbed.make(TASK, max_episode_steps=STEPS)
    sc = scene.for_env(env)
    model, data = env.gym_env.unwrapped.model, env.gym_env.unwrapped.data
    obs = env.reset_arrays(seed=SEED).astype(np.float32)
    out, torques = [], np.zeros(model.nu)
    for _ in range(STEPS):
        pos, quat = sc.poses()
        links = {model.body(b).name: homogeneous(data.xanchor[model.body_jntadr[b]] if b > 1 else data.xpos[b],
                                                 data.xquat[b]) for b in range(1, model.nbody)}
        out.append((pos.copy(), quat.copy(), env.raw_state()[0].copy(), links, torques))
        action = policy(obs[None], np.array([OMEGA], dtype=np.float32))[0]
        torques = model.actuator_gear[:, 0] * np.clip(action.reshape(-1), -1, 1)  # 2 agents x 3 joints, in order
        obs, _, term, trunc = env.step_arrays(action)
        obs = obs.astype(np.float32)
    return out, env.spec.control_dt, sc


def test_markers_tf_joint_states_and_urdf_match_mujoco(ros, actor_and_bundle, tmp_path):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray
    from moma_common import graph
    procs, lis = ros
    _, path = actor_and_bundle
    got, lock = {"markers": [], "joints": [], "tf": [], "static": [], "urdf": []}, threading.Lock()
    keep = lambda key: lambda m: (lock.acquire(), got[key].append(m), lock.release())
    lis.node.create_subscription(MarkerArray, "/moma/markers", keep("markers"), 100)
    lis.node.create_subscription(JointState, "/moma/joint_states", keep("joints"), 100)
    lis.node.create_subscription(TFMessage, "/tf", keep("tf"), 100)
    lis.node.create_subscription(TFMessage, "/tf_static", keep("static"), graph.TF_STATIC)
    lis.node.create_subscription(String, "/moma/robot_description", keep("urdf"), graph.LATCHED)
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
        assert {m.header.frame_id for m in msg.markers} == {"world"}
        got_pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msg.markers])
        got_q = np.array([[m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z]
                          for m in msg.markers])
        np.testing.assert_allclose(got_pos, pos, atol=1e-9)
        np.testing.assert_allclose(got_q, quat, atol=1e-9)
    names = list(joints[0].name)
    assert names == ["rootx", "rootz", "rooty", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"]
    from moma_ac.core import testbed
    qpos_adr, _ = testbed.make(TASK).joint_addresses()
    for msg in joints:
        k = round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) / dt)
        assert msg.header.frame_id == "base_link"
        np.testing.assert_allclose(msg.position, states[k][2][[qpos_adr[n] for n in names]], atol=1e-9)
        # effort: N.m the motors applied in the step before this state (none on the root joints, none at k = 0)
        np.testing.assert_allclose(msg.effort, [0.0, 0.0, 0.0, *states[k][4]], atol=1e-9)
    assert any(np.abs(m.effort).max() > 1.0 for m in joints)

    # TF: world -> odom (identity) and base_link -> torso (fixed) latched on /tf_static; odom -> base_link and
    # every joint's parent -> child on /tf at each step: chained from world, MuJoCo's link poses
    with lock:
        static = [t for m in got["static"] for t in m.transforms]
        urdf_text = got["urdf"][-1].data
    edge = lambda t: (t.header.frame_id, t.child_frame_id)
    as_matrix = lambda t: homogeneous([t.transform.translation.x, t.transform.translation.y, t.transform.translation.z],
                                      [t.transform.rotation.w, t.transform.rotation.x, t.transform.rotation.y,
                                       t.transform.rotation.z])
    assert [edge(t) for t in static] == [("world", "odom"), ("base_link", "torso")]
    np.testing.assert_array_equal(as_matrix(static[0]), np.eye(4))
    urdf = yourdfpy.URDF.load(io.StringIO(urdf_text), build_scene_graph=True, load_meshes=False)
    fk_error, compared = 0.0, 0
    for msg in tfs:
        k = round((msg.transforms[0].header.stamp.sec + msg.transforms[0].header.stamp.nanosec * 1e-9) / dt)
        assert {graph.stamp_to_ns(t.header.stamp) for t in msg.transforms} == {round(k * dt * 1e9)}
        world = poses_in_world({t.child_frame_id: (t.header.frame_id, as_matrix(t)) for t in static + list(msg.transforms)})
        assert set(world) == {"odom", *urdf.link_map}  # every URDF link (base_link, torso, ...) reached from world
        for link, pose in states[k][3].items():
            np.testing.assert_allclose(world[link], pose, atol=1e-9)
        # the URDF's forward kinematics at the joint positions published for the same stamp
        (js,) = [m for m in joints if round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / dt) == k] or [None]
        if js is None:
            continue
        urdf.update_cfg({n: p for n, p in zip(js.name, js.position) if n in urdf.joint_map})
        compared += 1
        for link, pose in states[k][3].items():
            fk_error = max(fk_error, np.abs(world["base_link"] @ urdf.get_transform(link, "base_link") - pose).max())
    print(f"URDF forward kinematics vs MuJoCo: max error {fk_error:.3g} at {compared} published steps")
    assert compared >= 1 and fk_error < 1e-6

    png = tmp_path / "markers.png"
    sys.path.insert(0, str(REPO / "scripts"))
    import draw_markers
    draw_markers.draw(markers[-1], str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
