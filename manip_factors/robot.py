"""The Franka Panda arm (7 joints, fingers locked open) via pinocchio, loaded once and shared.

Every robot in a scene shares one `PandaArm`; a `Robot` is the arm plus a fixed base pose.
Poses and Jacobians here are in the robot's base frame, in GTSAM's tangent convention
([ω, v], right/body perturbation). The collision model is the URDF's primitive one, with each
cylinder-plus-end-spheres triple merged into the exact capsule it describes.
"""

from __future__ import annotations

import contextlib
import functools
import sys
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import coal
import gtsam
import numpy as np
import pinocchio as pin

from manip_factors.geometry import bounding_radius, cross

URDF_RELATIVE = "example-robot-data/robots/panda_description/urdf/panda_collision.urdf"
TCP_FRAME = "panda_hand_tcp"  # between the finger pads, 0.1034 m beyond panda_hand along its z
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
FINGER_OPENING = 0.04  # each finger's travel when locked: fully open, 8 cm between them
READY_Q = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])  # franka's "ready" pose
STATE_CACHE_SIZE = 256  # memoised collision states (distinct q's): a graph's configurations
TO_GTSAM = np.array([3, 4, 5, 0, 1, 2])  # pinocchio [v, ω] rows -> gtsam [ω, v]


def find_panda_urdf() -> tuple[Path, Path]:
    """Locate (urdf, share dir) of the Panda in the installed example-robot-data wheel (data only, no loader)."""
    roots = [Path(p) / "cmeel.prefix" / "share" for p in sys.path if p]
    with contextlib.suppress(metadata.PackageNotFoundError):
        roots.insert(0, Path(str(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))))
    for share in roots:
        if (share / URDF_RELATIVE).is_file():
            return share / URDF_RELATIVE, share
    raise FileNotFoundError(
        f"Panda URDF '{URDF_RELATIVE}' not found under any cmeel.prefix/share; "
        "install the example-robot-data wheel (pip install example-robot-data==6.0.0)"
    )


@dataclass(frozen=True)
class Primitive:
    """One collision primitive rigidly attached to a joint of the arm."""

    name: str
    link: int  # index into PandaArm.link_names: collision rows are grouped by link
    joint: int  # pinocchio joint id it moves with (0: the fixed base)
    rotation: np.ndarray  # its placement in the joint frame
    translation: np.ndarray
    shape: coal.ShapeBase
    radius: float  # bounding-sphere radius about its origin, for broad-phase culling


def _homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = rotation, translation
    return H


def _merge_capsules(geoms: list[pin.GeometryObject]) -> list[tuple[pin.GeometryObject, coal.ShapeBase]]:
    """Replace each cylinder whose two end caps are spheres of its radius by that capsule; keep the rest."""
    used: set[int] = set()
    out = []
    for i, g in enumerate(geoms):
        if not isinstance(g.geometry, coal.Cylinder):
            continue
        r, h = g.geometry.radius, g.geometry.halfLength
        axis = g.placement.rotation[:, 2]
        caps = []
        for j, s in enumerate(geoms):
            if j in used or s.parentJoint != g.parentJoint or not isinstance(s.geometry, coal.Sphere):
                continue
            offset = s.placement.translation - g.placement.translation
            if (
                abs(s.geometry.radius - r) < 1e-9
                and min(np.linalg.norm(offset - h * axis), np.linalg.norm(offset + h * axis)) < 1e-3
            ):
                caps.append(j)
        if len(caps) == 2:
            used.update([i, *caps])
            out.append((g, coal.Capsule(r, 2 * h)))
    out += [(g, g.geometry) for i, g in enumerate(geoms) if i not in used]
    return out


@dataclass(frozen=True)
class ArmState:
    """The arm's kinematics at one q, computed once for every constraint that reads q.

    Collision primitives' rotations (n,3,3) and origins (n,3) in the base frame, the arm's 6x7 joint
    Jacobian in pinocchio's WORLD frame (here the base): [v at the origin; ω], and the TCP pose in the
    base frame with its 6x7 body Jacobian in GTSAM's [ω, v] order."""

    rotations: np.ndarray
    translations: np.ndarray
    jacobian: np.ndarray
    gripper: gtsam.Pose3
    gripper_jacobian: np.ndarray
    placed: dict = field(default_factory=dict, compare=False, repr=False)  # base pose bytes -> world-frame bodies


def _load_arm_model() -> tuple[pin.Model, pin.GeometryModel]:
    """The Panda URDF with its collision geometry, fingers locked open (7 arm joints)."""
    urdf, share = find_panda_urdf()
    full, geom = pin.buildModelsFromUrdf(
        str(urdf), package_dirs=[str(share)], geometry_types=pin.GeometryType.COLLISION
    )
    q_ref = pin.neutral(full)
    lock = [full.getJointId(n) for n in FINGER_JOINTS if full.existJointName(n)]
    for jid in lock:
        q_ref[full.joints[jid].idx_q] = FINGER_OPENING
    return pin.buildReducedModel(full, geom, lock, q_ref) if lock else (full, geom)


def _primitives(model: pin.Model, geom: pin.GeometryModel) -> tuple[tuple[str, ...], tuple[Primitive, ...]]:
    """The arm's link names (collision rows) and its primitives (URDF cylinders+caps merged into capsules)."""
    merged = _merge_capsules(list(geom.geometryObjects))
    links = sorted({model.frames[g.parentFrame].name for g, _ in merged}, key=model.getFrameId)
    return tuple(links), tuple(
        Primitive(
            name=g.name,
            link=links.index(model.frames[g.parentFrame].name),
            joint=int(g.parentJoint),
            rotation=g.placement.rotation.copy(),
            translation=g.placement.translation.copy(),
            shape=shape,
            radius=bounding_radius(shape),
        )
        for g, shape in merged
    )


class PandaArm:
    """The shared kinematic and collision model of a Panda arm; not thread-safe (one pinocchio Data)."""

    def __init__(self) -> None:
        self.model, geometry = _load_arm_model()
        self.data = self.model.createData()
        self.nq: int = self.model.nq
        self.lower: np.ndarray = self.model.lowerPositionLimit.copy()
        self.upper: np.ndarray = self.model.upperPositionLimit.copy()
        self.neutral: np.ndarray = READY_Q.copy()  # gripper down in front of the base: a good IK start
        self.tcp_frame: int = self.model.getFrameId(TCP_FRAME)
        self.link_names, self.primitives = _primitives(self.model, geometry)
        self.shapes: tuple[coal.ShapeBase, ...] = tuple(p.shape for p in self.primitives)
        self.primitive_link = np.array([p.link for p in self.primitives])
        self.primitive_radius = np.array([p.radius for p in self.primitives])
        self._joint_of = np.array([p.joint for p in self.primitives])
        self._support_cols = [
            self.model.joints[p.joint].idx_v + self.model.joints[p.joint].nv if p.joint else 0 for p in self.primitives
        ]
        self._local = np.stack([_homogeneous(p.rotation, p.translation) for p in self.primitives])
        chain = np.cumsum([0.0] + [np.linalg.norm(M.translation) for M in self.model.jointPlacements[1:]])
        self.reach: float = max(chain[p.joint] + np.linalg.norm(p.translation) + p.radius for p in self.primitives)
        self._states: dict[bytes, ArmState] = {}

    def gripper_pose(self, q: np.ndarray) -> gtsam.Pose3:
        """TCP pose in the base frame: forward kinematics of the frame between the fingers."""
        pin.forwardKinematics(self.model, self.data, q)
        return gtsam.Pose3(pin.updateFramePlacement(self.model, self.data, self.tcp_frame).homogeneous)

    def gripper_pose_and_jacobian(self, q: np.ndarray) -> tuple[gtsam.Pose3, np.ndarray]:
        """TCP pose in the base frame and its 6x7 body Jacobian in GTSAM's [ω, v] order (from `collision_state`)."""
        state = self.collision_state(q)
        return state.gripper, state.gripper_jacobian

    def collision_state(self, q: np.ndarray) -> ArmState:
        """The arm's kinematics at q (`ArmState`): one pinocchio pass for every constraint on q.

        Memoised on the exact bytes of q: in one linearization every constraint of q_t shares it.
        """
        key = np.asarray(q, dtype=np.float64).tobytes()
        state = self._states.get(key)
        if state is None:
            pin.computeJointJacobians(self.model, self.data, q)
            placed = np.array([M.homogeneous for M in self.data.oMi])[self._joint_of] @ self._local
            tcp = pin.updateFramePlacement(self.model, self.data, self.tcp_frame)
            J_tcp = pin.getFrameJacobian(self.model, self.data, self.tcp_frame, pin.LOCAL)
            state = ArmState(
                placed[:, :3, :3], placed[:, :3, 3], self.data.J.copy(), gtsam.Pose3(tcp.homogeneous), J_tcp[TO_GTSAM]
            )
            if len(self._states) >= STATE_CACHE_SIZE:
                del self._states[next(iter(self._states))]
            self._states[key] = state
        return state

    def point_gradient(self, state: ArmState, primitive: int, point: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """d(direction · p)/dq (7,) for a base-frame point p fixed on a primitive's link, from a `collision_state`.

        With v_p = v_origin + ω × p: direction · v_p = direction · v_origin + (p × direction) · ω.
        """
        cols = self._support_cols[primitive]  # serial chain: only the joints up to the link move it
        grad = np.zeros(self.nq)
        grad[:cols] = direction @ state.jacobian[:3, :cols] + cross(point, direction) @ state.jacobian[3:, :cols]
        return grad


@functools.cache
def panda_arm() -> PandaArm:
    """The one shared Panda model, loaded on first use."""
    return PandaArm()


@dataclass(frozen=True)
class Robot:
    """A Panda arm standing at a fixed base pose in the world."""

    base: gtsam.Pose3
    arm: PandaArm = field(default_factory=panda_arm, repr=False, compare=False)

    @functools.cached_property
    def base_key(self) -> bytes:
        """The exact bytes of the base pose: the key of per-base memos (an id could be reused)."""
        return np.asarray(self.base.matrix()).tobytes()
