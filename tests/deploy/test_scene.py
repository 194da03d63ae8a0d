"""moma_ac.deploy.scene: the viewer primitives of a task match MuJoCo's geoms (pure, no ROS)."""
import mujoco
import numpy as np
import pytest

from moma_ac.deploy import scene
from moma_ac.core import testbed


@pytest.mark.parametrize("task", ["HalfCheetah-2x3", "Hopper-3x1", "Walker2d-2x3"])
def test_shapes_and_poses_are_mujocos_geoms(task):
    env = testbed.make(task)
    env.reset_arrays(seed=1)
    for _ in range(20):
        env.step_arrays(np.random.default_rng(0).uniform(-1, 1, (env.spec.n_agents, env.spec.act_dim)))
    model, data = env.gym_env.unwrapped.model, env.gym_env.unwrapped.data
    sc = scene.for_env(env)
    pos, quat = sc.poses()
    capsules = [i for i in range(model.ngeom) if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert len(sc.shapes) == model.ngeom + 2 * len(capsules)  # a capsule = cylinder + two end spheres
    for k, s in enumerate(sc.shapes):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat[k])
        np.testing.assert_allclose(R, data.geom_xmat[s.geom], atol=1e-12)
        axis = data.geom_xmat[s.geom].reshape(3, 3)[:, 2]
        np.testing.assert_allclose(pos[k], data.geom_xpos[s.geom] + s.offset * axis, atol=1e-12)
        if s.geom in capsules and s.kind == "cylinder":
            r, half = model.geom_size[s.geom][:2]
            assert s.scale == pytest.approx((2 * r, 2 * r, 2 * half))
    caps = [s for s in sc.shapes if "/cap" in s.name]
    assert {abs(s.offset) for s in caps} == {float(model.geom_size[c][1]) for c in capsules}
