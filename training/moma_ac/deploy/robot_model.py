"""The robot of a task as a URDF and as TF transforms, read from a MuJoCo model object (numpy only, no ROS import).

Links are the MuJoCo bodies below the world, each with its inertial (mass, principal inertia at the body's
centre of mass) and its geoms as visual and collision geometry (a capsule, which URDF lacks, is a cylinder and
two spheres, as in deploy.scene). A URDF link's frame sits on its joint, so a link's frame is its body's frame
moved to the joint's anchor (MuJoCo's `xanchor`; the body origin itself for HalfCheetah, whose joints sit there).
Joints are the bodies' one hinge or slide (revolute with MuJoCo's range, continuous when unlimited, prismatic),
with the actuators' gear x control bound as the effort limit (N.m for a hinge, N for a slide) and MuJoCo's
damping and friction loss.

The root body (torso) moves by the root joints (rootx, rootz, rooty: a planar base, or a free joint): they are
the floating base and not URDF joints. The URDF's root is `base_link`, a link without inertia (KDL, which
robot_state_publisher uses, ignores a root link's inertia) fixed to the root body; TF gives its pose
(odom -> base_link), from the simulator's ground truth.
"""
from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from moma_ac.util.errors import MomaError

BASE_LINK = "base_link"
# MuJoCo's enum values (mjtGeom, mjtJoint, mjtTrn: stable since MuJoCo 2.0), so that this module needs no mujoco import
GEOM_PLANE, GEOM_HFIELD, GEOM_SPHERE, GEOM_CAPSULE, GEOM_ELLIPSOID, GEOM_CYLINDER, GEOM_BOX, GEOM_MESH = range(8)
JOINT_FREE, JOINT_BALL, JOINT_SLIDE, JOINT_HINGE = range(4)
TRN_JOINT = 0
# URDF requires a velocity limit on every revolute and prismatic joint; MuJoCo sets none
NO_VELOCITY_LIMIT = 1000.0


@dataclass(frozen=True)
class Joint:
    """A URDF joint: `origin` is the child link's frame in the parent link's frame at joint value 0."""
    name: str
    kind: str             # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    xyz: tuple
    quat: tuple           # w, x, y, z
    axis: tuple = (1.0, 0.0, 0.0)
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 0.0
    damping: float = 0.0
    friction: float = 0.0


class RobotModel:
    """The URDF (`urdf()`) and the link poses (`link_poses(data)`) of a MuJoCo model's robot."""

    def __init__(self, model, name: str, data=None):
        self.name, self.model, self.data = name, model, data  # data: the MjData the sim steps (for_env's)
        if model.nbody < 2:
            raise MomaError("the MuJoCo model has no body below the world: no robot to describe")
        roots = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
        if len(roots) != 1:
            names = [model.body(b).name for b in roots]
            raise MomaError(f"the MuJoCo model has {len(roots)} bodies on the world ({names}): one robot root expected")
        self.root_body = roots[0]
        self.root = model.body(self.root_body).name
        self.bodies = list(range(1, model.nbody))  # URDF link k + 1 (after base_link) is body self.bodies[k]
        self.link_names = [BASE_LINK] + [model.body(b).name for b in self.bodies]
        if len(set(self.link_names)) != len(self.link_names) or "" in self.link_names:
            raise MomaError(f"body names must be unique and non-empty to name URDF links: {self.link_names}")
        self.anchor = np.zeros((model.nbody, 3))  # each body's link frame in the body frame
        self.joint_of = {}  # body -> its one MuJoCo joint id
        for b in self.bodies:
            if b == self.root_body:
                continue
            self.joint_of[b] = self._one_joint(model, b)
            if self.joint_of[b] is not None:
                self.anchor[b] = model.jnt_pos[self.joint_of[b]]
        self.joints = [Joint(f"{BASE_LINK}_to_{self.root}", "fixed", BASE_LINK, self.root, (0.0,) * 3,
                             (1.0, 0.0, 0.0, 0.0))]
        self.joints += [self._joint(model, b) for b in self.bodies if b != self.root_body]

    # --- building ---
    @staticmethod
    def _one_joint(model, b: int):
        n, first = int(model.body_jntnum[b]), int(model.body_jntadr[b])
        if n == 0:
            return None
        kinds = [int(model.jnt_type[j]) for j in range(first, first + n)]
        if n > 1 or kinds[0] not in (JOINT_HINGE, JOINT_SLIDE):
            raise MomaError(f"body {model.body(b).name!r} has joints {[model.joint(j).name for j in range(first, first + n)]}"
                            " of types " + str(kinds) + ": a URDF link takes one hinge or slide joint (only the root "
                            "body may have several: the floating base)")
        if model.qpos0[model.jnt_qposadr[first]] != 0.0:
            raise MomaError(f"joint {model.joint(first).name!r} has ref != 0: not supported in the URDF")
        return first

    def _joint(self, model, b: int) -> Joint:
        parent = int(model.body_parentid[b])
        child_name, parent_name = model.body(b).name, model.body(parent).name
        q = model.body_quat[b]
        xyz = model.body_pos[b] - self.anchor[parent] + quat_rotate(q, self.anchor[b])
        j = self.joint_of[b]
        if j is None:
            return Joint(f"{parent_name}_to_{child_name}", "fixed", parent_name, child_name, _t(xyz), _t(q))
        hinge, limited = int(model.jnt_type[j]) == JOINT_HINGE, bool(model.jnt_limited[j])
        if not hinge and not limited:
            raise MomaError(f"slide joint {model.joint(j).name!r} is unlimited: a URDF prismatic joint needs limits")
        kind = ("revolute" if limited else "continuous") if hinge else "prismatic"
        lower, upper = (float(x) for x in model.jnt_range[j]) if limited else (0.0, 0.0)
        dof = int(model.jnt_dofadr[j])
        return Joint(model.joint(j).name, kind, parent_name, child_name, _t(xyz), _t(q), _t(model.jnt_axis[j]),
                     lower, upper, effort_limit(model, j), float(model.dof_damping[dof]),
                     float(model.dof_frictionloss[dof]))

    # --- URDF text ---
    def urdf(self) -> str:
        """The URDF (XML text). Link and joint names are MuJoCo's; frames carry no prefix (TF's frame_prefix is
        the publisher's, as robot_state_publisher's is)."""
        m = self.model
        out = ['<?xml version="1.0"?>',
               f"<!-- generated by moma_ac.deploy.robot_model from the MuJoCo model of {self.name}; the root body's "
               "joints are the floating base (TF odom -> base_link), not URDF joints -->",
               f"<robot name={quoteattr(self.name)}>", f'  <link name="{BASE_LINK}"/>']
        for b in self.bodies:
            out += self._link_xml(m, b)
        for jt in self.joints:
            out += _joint_xml(jt)
        out.append("</robot>")
        return "\n".join(out) + "\n"

    def _link_xml(self, m, b: int) -> list[str]:
        a = self.anchor[b]
        lines = [f"  <link name={quoteattr(m.body(b).name)}>", "    <inertial>",
                 f"      {_origin(m.body_ipos[b] - a, m.body_iquat[b])}", f'      <mass value="{_f(m.body_mass[b])}"/>',
                 '      <inertia ixx="{}" ixy="0" ixz="0" iyy="{}" iyz="0" izz="{}"/>'.format(*map(_f, m.body_inertia[b])),
                 "    </inertial>"]
        for g in np.flatnonzero(m.geom_bodyid == b):
            name = m.geom(g).name or f"geom_{g}"
            rgba = " ".join(str(np.float32(x)) for x in m.geom_rgba[g])  # float32 in MuJoCo: 0.8, not 0.800000011920929
            collides = bool(m.geom_contype[g] or m.geom_conaffinity[g])
            for k, (shape, offset) in enumerate(urdf_shapes(m, g, name)):
                pos = m.geom_pos[g] - a + quat_rotate(m.geom_quat[g], np.array([0.0, 0.0, offset]))
                origin = _origin(pos, m.geom_quat[g])
                label = name if k == 0 else f"{name}/cap{'+' if offset > 0 else '-'}"
                lines += [f"    <visual name={quoteattr(label)}>", f"      {origin}",
                          f"      <geometry>{shape}</geometry>",
                          f'      <material name={quoteattr(label + "/rgba")}><color rgba="{rgba}"/></material>',
                          "    </visual>"]
                if collides:
                    lines += [f"    <collision name={quoteattr(label)}>", f"      {origin}",
                              f"      <geometry>{shape}</geometry>", "    </collision>"]
        return lines + ["  </link>"]

    # --- poses (what TF carries) ---
    def link_poses(self, data) -> tuple[np.ndarray, np.ndarray]:
        """World position [n_links, 3] and orientation [n_links, 4] (w, x, y, z) of every link, in
        `self.link_names` order (base_link = the root body's frame), from MuJoCo's current state."""
        b = np.array([self.root_body] + self.bodies)
        R = data.xmat[b].reshape(-1, 3, 3)
        return data.xpos[b] + np.einsum("kij,kj->ki", R, self.anchor[b]), data.xquat[b].copy()

    def joint_transforms(self, data, joints) -> tuple[np.ndarray, np.ndarray]:
        """Parent -> child transform (translation [k, 3], rotation [k, 4] w, x, y, z) of each Joint in `joints`,
        from MuJoCo's current state: what TF carries for them."""
        pos, quat = self.link_poses(data)
        index = {n: k for k, n in enumerate(self.link_names)}
        p = np.array([index[j.parent] for j in joints], dtype=np.int64)
        c = np.array([index[j.child] for j in joints], dtype=np.int64)
        inv = quat_conjugate(quat[p])
        return quat_rotate(inv, pos[c] - pos[p]), quat_multiply(inv, quat[c])


def effort_limit(model, joint: int) -> float:
    """The largest |force| the actuators on `joint` can apply: sum of gear x max |control| (capped by their
    force range where limited); 0 for a joint without actuators. Raises MomaError for an unbounded one."""
    total = 0.0
    for a in np.flatnonzero((model.actuator_trntype == TRN_JOINT) & (model.actuator_trnid[:, 0] == joint)):
        bound = abs(model.actuator_gear[a, 0]) * np.abs(model.actuator_ctrlrange[a]).max() \
            if model.actuator_ctrllimited[a] else np.inf
        if model.actuator_forcelimited[a]:
            bound = min(bound, np.abs(model.actuator_forcerange[a]).max())
        if not np.isfinite(bound):
            raise MomaError(f"actuator {a} on joint {model.joint(joint).name!r} has no control or force range: "
                            "no effort limit for the URDF")
        total += float(bound)
    return total


def urdf_shapes(model, g: int, name: str) -> list[tuple[str, float]]:
    """(URDF <geometry> content, offset along the geom's z) of geom g: one shape, or three for a capsule."""
    kind, size = int(model.geom_type[g]), model.geom_size[g]
    if kind == GEOM_SPHERE:
        return [(f'<sphere radius="{_f(size[0])}"/>', 0.0)]
    if kind == GEOM_BOX:
        return [('<box size="{} {} {}"/>'.format(*(_f(2 * s) for s in size)), 0.0)]
    if kind in (GEOM_CYLINDER, GEOM_CAPSULE):
        shapes = [(f'<cylinder radius="{_f(size[0])}" length="{_f(2 * size[1])}"/>', 0.0)]
        if kind == GEOM_CAPSULE:
            shapes += [(f'<sphere radius="{_f(size[0])}"/>', s * float(size[1])) for s in (1.0, -1.0)]
        return shapes
    raise MomaError(f"geom {name!r} of body {model.body(model.geom_bodyid[g]).name!r} has MuJoCo type {kind}: "
                    "only spheres, boxes, cylinders and capsules become URDF geometry")


def for_env(env) -> RobotModel:
    """The robot of a moma_ac.core testbed env (its MuJoCo model and data), named by its task id."""
    core = getattr(getattr(env, "gym_env", None), "unwrapped", None)
    if not hasattr(core, "model"):
        raise MomaError(f"task {env.spec.task_id!r} has no MuJoCo model: no robot model (URDF) for it")
    return RobotModel(core.model, env.spec.task_id, core.data)


# --- quaternions (w, x, y, z), vectorised over leading axes ---
def quat_multiply(a, b) -> np.ndarray:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_conjugate(q) -> np.ndarray:
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_rotate(q, v) -> np.ndarray:
    """v rotated by unit quaternion q."""
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_to_rpy(q) -> tuple[float, float, float]:
    """URDF's roll, pitch, yaw (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) of unit quaternion q."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    sp = 2.0 * (w * y - z * x)
    if abs(sp) >= 1.0 - 1e-12:  # gimbal lock (pitch +-90 degrees): the roll folds into the yaw
        return 0.0, float(np.copysign(np.pi / 2, sp)), float(-2.0 * np.copysign(1.0, sp) * np.arctan2(x, w))
    return (float(np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))), float(np.arcsin(sp)),
            float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))))


def _joint_xml(j: Joint) -> list[str]:
    lines = [f"  <joint name={quoteattr(j.name)} type={quoteattr(j.kind)}>", f"    <parent link={quoteattr(j.parent)}/>",
             f"    <child link={quoteattr(j.child)}/>", f"    {_origin(j.xyz, j.quat)}"]
    if j.kind != "fixed":
        lines.append('    <axis xyz="{} {} {}"/>'.format(*map(_f, j.axis)))
        bounds = f'lower="{_f(j.lower)}" upper="{_f(j.upper)}" ' if j.kind != "continuous" else ""
        lines.append(f'    <limit {bounds}effort="{_f(j.effort)}" velocity="{_f(NO_VELOCITY_LIMIT)}"/>'
                     "  <!-- MuJoCo sets no velocity limit; URDF requires one -->")
        lines.append(f'    <dynamics damping="{_f(j.damping)}" friction="{_f(j.friction)}"/>')
    return lines + ["  </joint>"]


def _origin(xyz, quat) -> str:
    return '<origin xyz="{} {} {}" rpy="{} {} {}"/>'.format(*map(_f, xyz), *map(_f, quat_to_rpy(quat)))


def _f(x) -> str:
    """A float as the shortest text that reads back to the same double (repr), -0 as 0."""
    return repr(float(x) + 0.0)


def _t(v) -> tuple:
    return tuple(float(x) for x in v)
