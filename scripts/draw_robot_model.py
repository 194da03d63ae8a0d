"""Draw a task's URDF (moma-urdf, the sim's robot_description) at a recorded pose beside MuJoCo's render of the
same step: `python scripts/draw_robot_model.py --out media/robot_model.png [--bundle bundles/HalfCheetah-2x3]
[--step 60]`. The pose is the shipped bundle's offline episode at that step (what the sim's joint_states and TF
carry for it: joint positions and the root body's pose); the left panel is yourdfpy's forward kinematics of the
URDF with its visual geometry, seen from the side (x-z), the right one MuJoCo's offscreen render."""
from __future__ import annotations

import argparse
import io
import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def silhouette(T: np.ndarray, geometry) -> np.ndarray:
    """x-z outline of one URDF primitive placed at the 4x4 pose T."""
    from scipy.spatial import ConvexHull
    if geometry.sphere is not None:
        t = np.linspace(0, 2 * np.pi, 40)
        r = geometry.sphere.radius
        return np.stack([T[0, 3] + r * np.cos(t), T[2, 3] + r * np.sin(t)], 1)
    if geometry.box is not None:
        h = np.asarray(geometry.box.size) / 2
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    else:  # cylinder along its z
        c = geometry.cylinder
        t = np.linspace(0, 2 * np.pi, 24)
        ring = np.stack([c.radius * np.cos(t), c.radius * np.sin(t)], 1)
        local = np.vstack([np.c_[ring, np.full(len(t), s * c.length / 2)] for s in (-1, 1)])
    xz = (local @ T[:3, :3].T + T[:3, 3])[:, [0, 2]]
    return xz[ConvexHull(xz).vertices]


def recorded_state(bundle_path: str, step: int):
    """The env after `step` steps of the bundle's team at omega = (0.5, 0.5), seed 0 (the sim's episode 0)."""
    from moma_ac.core import testbed
    from moma_ac.deploy import bundle
    team = bundle.team_policy(bundle.load_team(bundle_path), per_message=True)
    task = bundle.read_manifest(bundle_path)["task_id"]
    env = testbed.make(task, render_mode="rgb_array")
    obs = env.reset_arrays(seed=0).astype(np.float32)
    omega = np.full((1, env.spec.n_objectives), 1.0 / env.spec.n_objectives, dtype=np.float32)
    for _ in range(step):
        obs = env.step_arrays(team(obs[None], omega)[0])[0].astype(np.float32)
    return env


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--bundle", default="bundles/HalfCheetah-2x3")
    p.add_argument("--step", type=int, default=60)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    import mujoco
    import yourdfpy
    from moma_ac.deploy import robot_model
    from moma_ac.util.plotting import pyplot, save

    env = recorded_state(args.bundle, args.step)
    robot = robot_model.for_env(env)
    model, data = robot.model, robot.data
    urdf = yourdfpy.URDF.load(io.StringIO(robot.urdf()), build_scene_graph=True, load_meshes=False)
    urdf.update_cfg({j: data.qpos[model.joint(j).qposadr[0]] for j in urdf.actuated_joint_names})
    pos, quat = robot.link_poses(data)  # TF's odom -> base_link: the root body's pose
    base, R = np.eye(4), np.zeros(9)
    mujoco.mju_quat2Mat(R, quat[0])
    base[:3, :3], base[:3, 3] = R.reshape(3, 3), pos[0]

    renderer = mujoco.Renderer(model, 360, 480)
    camera = mujoco.MjvCamera()
    camera.type, camera.trackbodyid, camera.distance = mujoco.mjtCamera.mjCAMERA_TRACKING, robot.root_body, 3.2
    camera.azimuth, camera.elevation, camera.lookat[:] = 90.0, 0.0, data.xpos[robot.root_body]
    renderer.update_scene(data, camera)
    image = renderer.render()

    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.4), dpi=110)
    for name, link in urdf.link_map.items():
        T = base @ urdf.get_transform(name, "base_link")
        for v in link.visuals:
            rgba = v.material.color.rgba if v.material is not None and v.material.color is not None else (0.5,) * 4
            pts = silhouette(T @ v.origin, v.geometry)
            left.fill(pts[:, 0], pts[:, 1], color=tuple(rgba[:3]), alpha=0.9, lw=0)
        left.plot(*T[[0, 2], 3], "k.", ms=4)  # the link frame (on its joint)
    x, z = pos[0][0], pos[0][2]
    left.axhline(0.0, color="0.4", lw=1)
    left.set_xlim(x - 1.45, x + 1.45)
    left.set_ylim(-0.15, z + 0.75)
    left.set_aspect("equal")
    left.set_xlabel("x in world (m)")
    left.set_ylabel("z (m)")
    left.set_title(f"URDF (yourdfpy FK), step {args.step}: links and visuals", fontsize=9)
    right.imshow(image)
    right.set_axis_off()
    right.set_title(f"MuJoCo's render of the same step ({robot.name})", fontsize=9)
    save(fig, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
