"""The MuJoCo scene of a task as viewer primitives (what RViz / Foxglove markers can draw), no ROS import.

One `Shape` per primitive: box, sphere, cylinder (a MuJoCo capsule, which viewers lack, is a cylinder and two
spheres at its ends; an ellipsoid is a scaled sphere). `poses()` gives every shape's world position and
orientation for the current MuJoCo state, in MuJoCo's world frame (TF's `world`; the robot's links are
deploy.robot_model's)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PLANE_HALF_SIZE = 20.0  # a MuJoCo plane of size 0 is infinite: drawn as a 40 m square
PLANE_THICKNESS = 0.002


@dataclass(frozen=True)
class Shape:
    name: str            # geom name (+ "/cap+" or "/cap-" for a capsule's end spheres)
    kind: str            # box | sphere | cylinder
    scale: tuple         # full extents along the shape's x, y, z (m)
    rgba: tuple
    geom: int            # MuJoCo geom index
    offset: float        # along the geom's local z (capsule caps), m


class Scene:
    def __init__(self, model, data):
        import mujoco

        self.mujoco, self.data = mujoco, data
        g = mujoco.mjtGeom
        shapes = []
        for i in range(model.ngeom):
            kind, size = int(model.geom_type[i]), model.geom_size[i].astype(float)
            name, rgba = model.geom(i).name or f"geom_{i}", tuple(float(x) for x in model.geom_rgba[i])
            if kind == g.mjGEOM_PLANE:
                sx, sy = (s if s > 0 else PLANE_HALF_SIZE for s in size[:2])
                shapes.append(Shape(name, "box", (2 * sx, 2 * sy, PLANE_THICKNESS), rgba, i, 0.0))
            elif kind == g.mjGEOM_SPHERE:
                shapes.append(Shape(name, "sphere", (2 * size[0],) * 3, rgba, i, 0.0))
            elif kind == g.mjGEOM_ELLIPSOID:
                shapes.append(Shape(name, "sphere", tuple(2 * size), rgba, i, 0.0))
            elif kind == g.mjGEOM_BOX:
                shapes.append(Shape(name, "box", tuple(2 * size), rgba, i, 0.0))
            elif kind in (g.mjGEOM_CAPSULE, g.mjGEOM_CYLINDER):
                r, half = size[0], size[1]
                shapes.append(Shape(name, "cylinder", (2 * r, 2 * r, 2 * half), rgba, i, 0.0))
                if kind == g.mjGEOM_CAPSULE:
                    shapes += [Shape(f"{name}/cap{s}", "sphere", (2 * r,) * 3, rgba, i, sign * half)
                               for s, sign in (("+", 1.0), ("-", -1.0))]
            # meshes and height fields: none in the MOMA tasks; not drawn
        self.shapes = shapes
        self._geom = np.array([s.geom for s in shapes], dtype=np.int64)
        self._offset = np.array([s.offset for s in shapes])

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions [k, 3], quaternions [k, 4] as w, x, y, z) of every shape, in the world frame."""
        R = self.data.geom_xmat[self._geom].reshape(-1, 3, 3)
        pos = self.data.geom_xpos[self._geom] + R[:, :, 2] * self._offset[:, None]
        quat = np.empty((len(self.shapes), 4))
        for k, mat in enumerate(self.data.geom_xmat[self._geom]):
            self.mujoco.mju_mat2Quat(quat[k], mat)
        return pos, quat


def for_env(env) -> Scene:
    """The scene of a moma_ac.core.testbed env."""
    return Scene(env.gym_env.unwrapped.model, env.gym_env.unwrapped.data)
