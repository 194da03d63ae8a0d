"""moma_ac.deploy.robot_model: the URDF of each task parses (yourdfpy), names MuJoCo's links and joints with their
axes, limits, gear and inertials, and its forward kinematics equals MuJoCo's poses; the link transforms the sim
puts on TF compose to the same poses; joint_states' effort is gear x control (pure, no ROS)."""
import io

import mujoco
import numpy as np
import pytest
import yourdfpy

from moma_ac.core import testbed
from moma_ac.deploy import robot_model
from moma_ac.deploy.joint_state import JointStateEncoder
from moma_ac.util.errors import MomaError

TASKS = ["HalfCheetah-2x3", "Hopper-3x1", "Walker2d-2x3"]


def homogeneous(pos, quat) -> np.ndarray:
    T, R = np.eye(4), np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    T[:3, :3], T[:3, 3] = R.reshape(3, 3), pos
    return T


def random_state(env, seed):
    """A random reachable-or-not configuration (kinematics do not care), MuJoCo's poses computed for it."""
    model, data = env.gym_env.unwrapped.model, env.gym_env.unwrapped.data
    data.qpos[:] = np.random.default_rng(seed).uniform(-1.5, 1.5, model.nq)
    mujoco.mj_kinematics(model, data)
    return model, data


def parse(robot) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.StringIO(robot.urdf()), build_scene_graph=True, load_meshes=False)


def test_enum_values_are_mujocos():
    """The module reads MuJoCo's arrays without importing mujoco: its enum constants must be MuJoCo's."""
    g, j = mujoco.mjtGeom, mujoco.mjtJoint
    assert (robot_model.GEOM_SPHERE, robot_model.GEOM_CAPSULE, robot_model.GEOM_CYLINDER, robot_model.GEOM_BOX) == \
        (g.mjGEOM_SPHERE, g.mjGEOM_CAPSULE, g.mjGEOM_CYLINDER, g.mjGEOM_BOX)
    assert (robot_model.JOINT_SLIDE, robot_model.JOINT_HINGE) == (j.mjJNT_SLIDE, j.mjJNT_HINGE)
    assert JointStateEncoder.HINGE_OR_SLIDE == (j.mjJNT_SLIDE, j.mjJNT_HINGE)
    assert robot_model.TRN_JOINT == mujoco.mjtTrn.mjTRN_JOINT


@pytest.mark.parametrize("task", TASKS)
def test_urdf_names_mujocos_links_and_joints_with_axes_limits_gear_and_inertia(task):
    env = testbed.make(task)
    model = env.gym_env.unwrapped.model
    urdf = parse(robot_model.for_env(env))
    assert urdf.validate(), urdf.errors
    bodies = [model.body(b).name for b in range(1, model.nbody)]
    assert set(urdf.link_map) == {"base_link", *bodies}
    assert urdf.base_link == "base_link" and urdf.link_map["base_link"].inertial is None
    root_joints = {"rootx", "rootz", "rooty"}  # the floating base: TF, not URDF joints
    hinges = [model.joint(j).name for j in range(model.njnt) if model.joint(j).name not in root_joints]
    assert urdf.actuated_joint_names == hinges
    for name in hinges:
        j, uj = model.joint(name), urdf.joint_map[name]
        assert uj.type == "revolute" and uj.child == model.body(j.bodyid[0]).name
        np.testing.assert_allclose(uj.axis, j.axis, atol=0)
        assert (uj.limit.lower, uj.limit.upper) == tuple(j.range)
        gear = [model.actuator_gear[a, 0] for a in range(model.nu) if model.actuator_trnid[a, 0] == j.id]
        assert uj.limit.effort == gear[0] > 0  # one motor per joint, control in [-1, 1]
    for b in range(1, model.nbody):
        inertial = urdf.link_map[model.body(b).name].inertial
        assert inertial.mass == model.body_mass[b]
        np.testing.assert_allclose(np.diag(inertial.inertia), model.body_inertia[b], atol=0)
        geoms = [model.geom(g).name for g in range(model.ngeom) if model.geom_bodyid[g] == b]
        visuals = [v.name for v in urdf.link_map[model.body(b).name].visuals]
        assert [v for v in visuals if "/cap" not in v] == geoms  # a capsule adds its two end spheres


@pytest.mark.parametrize("task", TASKS)
def test_forward_kinematics_of_the_urdf_equal_mujocos_poses(task):
    """At random joint values: every link frame, centre of mass and visual's pose from the URDF (yourdfpy's FK,
    the root placed at the root body's pose, as TF's odom -> base_link does) equals MuJoCo's to 1e-6."""
    env = testbed.make(task)
    robot = robot_model.for_env(env)
    urdf = parse(robot)
    worst = 0.0
    for seed in range(5):
        model, data = random_state(env, seed)
        urdf.update_cfg({j: data.qpos[model.joint(j).qposadr[0]] for j in urdf.actuated_joint_names})
        base = homogeneous(data.xpos[1], data.xquat[1])
        for b in range(1, model.nbody):
            name = model.body(b).name
            T = base @ urdf.get_transform(name, "base_link")
            # MuJoCo's frame of the body's joint: the anchor (xanchor) in the body's orientation
            jnt = model.body_jntadr[b] if model.body_jntnum[b] == 1 else -1
            want = homogeneous(data.xanchor[jnt] if jnt >= 0 else data.xpos[b], data.xquat[b])
            worst = max(worst, np.abs(T - want).max())
            com = T @ urdf.link_map[name].inertial.origin
            worst = max(worst, np.abs(com[:3, 3] - data.xipos[b]).max(),
                        np.abs(com[:3, :3] - data.ximat[b].reshape(3, 3)).max())
            for v in urdf.link_map[name].visuals:
                if "/cap" in v.name:
                    continue
                g = model.geom(v.name).id
                Tv = T @ v.origin
                worst = max(worst, np.abs(Tv[:3, 3] - data.geom_xpos[g]).max(),
                            np.abs(Tv[:3, :3] - data.geom_xmat[g].reshape(3, 3)).max())
    assert worst < 1e-6, worst


@pytest.mark.parametrize("task", TASKS)
def test_link_transforms_compose_to_mujocos_poses(task):
    """What the sim puts on TF: odom -> base_link (the root body's pose) and each joint's parent -> child from
    MuJoCo's state, chained from the root, give MuJoCo's link poses; the fixed joints' URDF origins too."""
    env = testbed.make(task)
    robot = robot_model.for_env(env)
    model, data = random_state(env, 7)
    pos, quat = robot.link_poses(data)
    world = {"base_link": homogeneous(pos[0], quat[0])}
    rel_pos, rel_quat = robot.joint_transforms(data, robot.joints)
    for j, p, q in zip(robot.joints, rel_pos, rel_quat):  # parents come before children
        world[j.child] = world[j.parent] @ homogeneous(p, q)
        if j.kind == "fixed":
            np.testing.assert_allclose(homogeneous(p, q), homogeneous(j.xyz, j.quat), atol=1e-12)
    for k, name in enumerate(robot.link_names):
        np.testing.assert_allclose(world[name], homogeneous(pos[k], quat[k]), atol=1e-9)
    np.testing.assert_allclose(pos[1:], [data.xanchor[model.body_jntadr[b]] if model.body_jntnum[b] == 1
                                         else data.xpos[b] for b in range(1, model.nbody)], atol=1e-12)


def test_joint_state_effort_is_gear_times_the_applied_control():
    env = testbed.make("HalfCheetah-2x3")
    model, data = env.gym_env.unwrapped.model, env.gym_env.unwrapped.data
    enc = JointStateEncoder(model)
    assert enc.names == ["rootx", "rootz", "rooty", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"]
    env.reset_arrays(seed=3)
    np.testing.assert_array_equal(enc.encode(data)[2], 0.0)  # no control applied yet
    action = np.random.default_rng(0).uniform(-1.5, 1.5, (2, 3))
    env.step_arrays(action)
    pos, vel, effort = enc.encode(data)
    gear = model.actuator_gear[:, 0]  # actuator k drives joint 3 + k
    np.testing.assert_allclose(effort, [0, 0, 0, *(gear * np.clip(action.reshape(-1), -1, 1))], atol=1e-12)
    np.testing.assert_array_equal(pos, data.qpos[:9])
    np.testing.assert_array_equal(vel, data.qvel[:9])


@pytest.mark.parametrize("xml, message", [
    ('<body name="a"><freejoint/><geom size=".1"/><body name="b"><joint name="ball" type="ball"/>'
     '<geom size=".1"/></body></body>', "one hinge or slide"),
    ('<body name="a"><freejoint/><geom size=".1"/><body name="b"><joint name="s" type="slide"/>'
     '<geom size=".1"/></body></body>', "unlimited"),
    ('<body name="a"><freejoint/><geom type="ellipsoid" size=".1 .2 .3"/></body>', "only spheres, boxes"),
    ('<body name="a"><freejoint/><geom size=".1"/></body><body name="c"><freejoint/><geom size=".1"/></body>',
     "one robot root"),
])
def test_what_urdf_cannot_say_is_refused_with_its_reason(xml, message):
    model = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{xml}</worldbody></mujoco>")
    with pytest.raises(MomaError, match=message):
        robot_model.RobotModel(model, "bad").urdf()


def test_rpy_of_a_quaternion_gives_its_rotation_at_gimbal_lock_too():
    """URDF origins are roll-pitch-yaw (R = Rz Ry Rx); pitch +-90 degrees (the hopper's foot inertia) folds the
    roll into the yaw."""
    def rpy_matrix(r, p, y):
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        return np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) \
            @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    rng = np.random.default_rng(0)
    quats = list(rng.normal(size=(200, 4)))
    for sign in (1.0, -1.0):
        for angle in np.linspace(-3, 3, 7):
            pitch, turn = np.zeros(4), np.zeros(4)
            mujoco.mju_axisAngle2Quat(pitch, np.array([0.0, 1.0, 0.0]), sign * np.pi / 2)
            mujoco.mju_axisAngle2Quat(turn, np.array([0.0, 0.0, 1.0]), angle)
            quats += [robot_model.quat_multiply(turn, pitch), robot_model.quat_multiply(pitch, turn)]
    for q in quats:
        q = q / np.linalg.norm(q)
        np.testing.assert_allclose(rpy_matrix(*robot_model.quat_to_rpy(q)), homogeneous((0, 0, 0), q)[:3, :3],
                                   atol=1e-9)


@pytest.mark.parametrize("task", ["HalfCheetah-2x3", "Hopper-3x1"])
def test_after_a_step_mujocos_poses_are_those_of_the_state_returned(task):
    """mj_step leaves xpos & co. at its last substep's start; the testbed brings them to the returned qpos, so
    what the sim puts on TF (link_poses) is the URDF's kinematics at the joint positions it publishes."""
    env = testbed.make(task)
    robot = robot_model.for_env(env)
    urdf = parse(robot)
    model, data = env.gym_env.unwrapped.model, env.gym_env.unwrapped.data
    env.reset_arrays(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step_arrays(rng.uniform(-1, 1, (env.spec.n_agents, env.spec.act_dim)))
        pos, quat = robot.link_poses(data)
        urdf.update_cfg({j: data.qpos[model.joint(j).qposadr[0]] for j in urdf.actuated_joint_names})
        slide = (data.qpos[:2] - model.qpos0[:2]) @ np.array([[1, 0, 0], [0, 0, 1]])  # MuJoCo: from the ref
        base = homogeneous(model.body_pos[1] + slide, quat[0])
        np.testing.assert_allclose(base[:3, 3], pos[0], atol=1e-12)  # the root body at rootx, rootz
        for k, name in enumerate(robot.link_names):
            np.testing.assert_allclose(base @ urdf.get_transform(name, "base_link"), homogeneous(pos[k], quat[k]),
                                       atol=1e-9)
