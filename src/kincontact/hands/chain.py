"""Serial-chain hands described as data (revolute joints, couplings, fingertip surfaces).

A :class:`ChainHand` is a :class:`~kincontact.hands.base.Hand` whose fingers are serial chains of revolute
joints hanging from fixed base poses in the hand (= world) frame. Some joints may be *coupled*: they are
driven from an independent joint as ``q_coupled = ratio * q_master + offset`` and are not part of
:attr:`ChainHand.joint_names` (a joint log measures only the independent joints).

Kinematic conventions (the same as URDF, so that :meth:`ChainHand.to_urdf` is a literal transcription):

* each finger starts at its base pose ``(base_rot, base_pos)`` = ``(R_hand_base, p_hand_base)``;
* joint ``k`` of a finger has an origin transform ``(origin_rot, origin_pos)`` from the frame of the
  previous link (the base for the first joint) to the joint frame, and a unit ``axis`` written in the
  joint frame (URDF's ``<axis>``; at ``q = 0`` the joint frame is the child link frame, so the axis is
  also "the axis in the parent link frame rotated by ``origin_rot``"; with the identity ``origin_rot``
  used by :func:`dlr_hand_ii` both readings coincide). The child link frame is the joint frame rotated
  by ``q_k`` about ``axis``;
* the tip frame is fixed to the last link by ``(tip_rot, tip_pos)`` = ``(R_link_tip, p_link_tip)``.

Poses are ``(R (…, 3, 3), p (…, 3))``; tip Jacobians are ``LOCAL_WORLD_ALIGNED`` (velocity of the tip
origin and angular velocity, world axes), see ``docs/conventions.md``. Everything is vectorised over
leading sample axes of ``q (…, nq)``. Lengths in metres, angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .._validate import as_array, check_rotations
from ..contact import skew
from ..errors import InputError, ModelError
from ..rotations import matrix_to_quat_wxyz, matrix_to_rpy, quat_wxyz_to_matrix, rotation_about, rpy_to_matrix
from ..surfaces import Sphere, Surface
from .base import Hand

__all__ = [
    "Joint",
    "Coupling",
    "Finger",
    "ChainHand",
    "dlr_hand_ii",
]


def _fmt(x: float) -> str:
    """Shortest decimal that round-trips to the same float (Python's ``repr``)."""
    x = float(x)
    return "0" if x == 0.0 else repr(x)


def _vec(v) -> str:
    return " ".join(_fmt(x) for x in v)


def _rot(R, name: str) -> np.ndarray:
    R = as_array(R, name, (3, 3))
    check_rotations(R, name)
    return R


def _pos(p, name: str) -> np.ndarray:
    return as_array(p, name, (3,))


# ---------------------------------------------------------------------------------------------------
# description
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Joint:
    """A revolute joint: ``name``, unit ``axis (3,)`` in the joint frame, origin transform from the parent link.

    ``origin_rot (3, 3)``, ``origin_pos (3,)`` (m): pose of the joint frame in the parent link frame (URDF
    ``<origin>``). ``lower``, ``upper``: joint limits (rad), used for checks and exported to URDF/MJCF.
    """

    name: str
    axis: np.ndarray
    origin_rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    origin_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    lower: float = -np.pi
    upper: float = np.pi
    type: str = "revolute"

    def __post_init__(self):
        where = f"joint {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"joint name: expected a non-empty string, got {self.name!r}")
        if self.type != "revolute":
            raise InputError(f"{where}: only revolute joints are supported, got type {self.type!r}")
        ax = as_array(self.axis, f"{where} axis", (3,))
        nrm = np.linalg.norm(ax)
        if abs(nrm - 1.0) > 1e-9:
            raise InputError(f"{where} axis: expected a unit vector, got norm {nrm:.6g}")
        object.__setattr__(self, "axis", ax / nrm)
        object.__setattr__(self, "origin_rot", _rot(self.origin_rot, f"{where} origin_rot"))
        object.__setattr__(self, "origin_pos", _pos(self.origin_pos, f"{where} origin_pos"))
        lo, hi = float(self.lower), float(self.upper)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise InputError(f"{where}: expected finite limits lower < upper, got ({self.lower!r}, {self.upper!r})")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)


@dataclass(frozen=True)
class Coupling:
    """``q[joint] = ratio * q[master] + offset``; ``master`` must be an independent joint of the hand."""

    joint: str
    master: str
    ratio: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Finger:
    """One finger: a serial chain of :class:`Joint` from ``base`` to a fingertip frame carrying ``surface``.

    ``base_rot``, ``base_pos``: pose of the finger base in the hand (world) frame. ``tip_rot``, ``tip_pos``:
    pose of the tip frame in the last link frame. ``surface``: the fingertip surface in tip coordinates.
    ``couplings``: :class:`Coupling` entries for joints of this finger driven by another joint.
    ``tip_name``: name of the tip frame (default ``f"{name}_tip"``); it is the hand's finger name.
    """

    name: str
    joints: tuple[Joint, ...]
    surface: Surface
    base_rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    base_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tip_rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    tip_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    couplings: tuple[Coupling, ...] = ()
    tip_name: str | None = None

    def __post_init__(self):
        where = f"finger {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"finger name: expected a non-empty string, got {self.name!r}")
        joints = tuple(self.joints)
        if not joints or not all(isinstance(j, Joint) for j in joints):
            raise InputError(f"{where}: expected a non-empty sequence of Joint objects")
        if not isinstance(self.surface, Surface):
            raise InputError(f"{where}: surface must be a kincontact Surface, got {type(self.surface).__name__}")
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "base_rot", _rot(self.base_rot, f"{where} base_rot"))
        object.__setattr__(self, "base_pos", _pos(self.base_pos, f"{where} base_pos"))
        object.__setattr__(self, "tip_rot", _rot(self.tip_rot, f"{where} tip_rot"))
        object.__setattr__(self, "tip_pos", _pos(self.tip_pos, f"{where} tip_pos"))
        cps = tuple(self.couplings)
        if not all(isinstance(c, Coupling) for c in cps):
            raise InputError(f"{where}: couplings must be Coupling objects")
        object.__setattr__(self, "couplings", cps)
        if self.tip_name is None:
            object.__setattr__(self, "tip_name", f"{self.name}_tip")


# ---------------------------------------------------------------------------------------------------
# the hand
# ---------------------------------------------------------------------------------------------------
class ChainHand(Hand):
    """A hand made of serial-chain :class:`Finger` objects (see the module docstring for the conventions).

    ``joint_names``: the independent joints, in finger order then chain order; coupled joints are driven
    from them. ``finger_names``: the tip frame names (``Finger.tip_name``). ``all_joint_names``: every
    joint including the coupled ones. ``lower``, ``upper`` ``(nq,)``: limits of the independent joints;
    ``all_lower``, ``all_upper``: of all joints.
    """

    def __init__(self, fingers: Sequence[Finger], name: str = "chain_hand"):
        fingers = tuple(fingers)
        if not fingers or not all(isinstance(f, Finger) for f in fingers):
            raise InputError("ChainHand: expected a non-empty sequence of Finger objects")
        self.name = str(name)
        self.fingers = fingers
        all_names = [j.name for f in fingers for j in f.joints]
        dup = sorted({n for n in all_names if all_names.count(n) > 1})
        if dup:
            raise ModelError(f"ChainHand: joint names must be unique, repeated: {dup}")
        tips = [str(f.tip_name) for f in fingers]  # Finger sets tip_name when it is None
        if len(set(tips)) != len(tips) or len({f.name for f in fingers}) != len(fingers):
            raise ModelError(f"ChainHand: finger and tip names must be unique, got {[f.name for f in fingers]} / {tips}")
        clash = set(tips) & set(all_names)
        if clash:
            raise ModelError(f"ChainHand: tip frame names clash with joint names: {sorted(clash)}")
        couplings = {}
        for f in fingers:
            own = {j.name for j in f.joints}
            for c in f.couplings:
                if c.joint not in own:
                    raise ModelError(f"finger {f.name!r}: coupling of unknown joint {c.joint!r} (joints {sorted(own)})")
                if c.joint in couplings:
                    raise ModelError(f"joint {c.joint!r} is coupled twice")
                couplings[c.joint] = c
        for c in couplings.values():
            if c.master not in all_names:
                raise ModelError(f"coupling of {c.joint!r}: unknown master joint {c.master!r}")
            if c.master in couplings:
                raise ModelError(f"coupling of {c.joint!r}: master {c.master!r} is itself coupled (use its master)")
            if not (np.isfinite(float(c.ratio)) and np.isfinite(float(c.offset))):
                raise InputError(f"coupling of {c.joint!r}: ratio and offset must be finite")
        self.couplings = couplings
        self.all_joint_names = tuple(all_names)
        self.joint_names = tuple(n for n in all_names if n not in couplings)
        self.finger_names = tuple(tips)
        #: ``{finger name: tip frame name}`` for fingers whose name differs from their tip's (``"thumb"``
        #: selects ``"thumb_tip"``, e.g. in ``--fingers``)
        self.finger_aliases = {f.name: f.tip_name for f in fingers if f.name != f.tip_name and f.name not in tips}
        self.surfaces = tuple(f.surface for f in fingers)
        nfull, nq = len(all_names), len(self.joint_names)
        A = np.zeros((nfull, nq))
        b = np.zeros(nfull)
        for k, nm in enumerate(all_names):
            if nm in couplings:
                c = couplings[nm]
                A[k, self.joint_names.index(c.master)] = float(c.ratio)
                b[k] = float(c.offset)
            else:
                A[k, self.joint_names.index(nm)] = 1.0
        self.coupling_matrix = A  # q_all = A q + b
        self.coupling_offset = b
        joints = [j for f in fingers for j in f.joints]
        self.all_lower = np.array([j.lower for j in joints])
        self.all_upper = np.array([j.upper for j in joints])
        idx = [all_names.index(n) for n in self.joint_names]
        self.lower = self.all_lower[idx]
        self.upper = self.all_upper[idx]
        # index of the first full joint of every finger
        self._offsets = np.cumsum([0] + [len(f.joints) for f in fingers])

    # ---- joints ------------------------------------------------------------------------------
    def full_q(self, q: np.ndarray) -> np.ndarray:
        """All joint angles ``(…, n_all)`` (coupled joints included) from the independent ``q (…, nq)``."""
        q = self.check_q(q)
        return q @ self.coupling_matrix.T + self.coupling_offset

    def finger_joints(self, finger: int | str) -> list[int]:
        """Indices into ``q`` of the independent joints that move finger ``finger`` (index or name)."""
        i = self._finger_index(finger)
        cols = self.coupling_matrix[self._offsets[i] : self._offsets[i + 1]]
        return [int(k) for k in np.flatnonzero(np.any(cols != 0, axis=0))]

    def _finger_index(self, finger) -> int:
        if isinstance(finger, str):
            for i, f in enumerate(self.fingers):
                if finger in (f.name, f.tip_name):
                    return i
            raise InputError(f"unknown finger {finger!r} (fingers {[f.name for f in self.fingers]})")
        return int(finger)

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean ``(…)``: all joints (coupled ones included) within their limits shrunk by ``margin`` (rad)."""
        qa = self.full_q(q)
        return np.all((qa >= self.all_lower + margin) & (qa <= self.all_upper - margin), axis=-1)

    # ---- kinematics ----------------------------------------------------------------------------
    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tip poses and Jacobians in one pass: ``R (…, n, 3, 3)``, ``p (…, n, 3)``, ``J (…, n, 6, nq)``."""
        q = self.check_q(q)
        qa = q @ self.coupling_matrix.T + self.coupling_offset
        lead = q.shape[:-1]
        n, nfull = self.n, len(self.all_joint_names)
        Rs = np.empty(lead + (n, 3, 3))
        ps = np.empty(lead + (n, 3))
        Jfull = np.zeros(lead + (n, 6, nfull))
        for i, f in enumerate(self.fingers):
            R = np.broadcast_to(f.base_rot, lead + (3, 3))
            p = np.broadcast_to(f.base_pos, lead + (3,))
            axes, origins = [], []
            for k, j in enumerate(f.joints):
                p = p + R @ j.origin_pos
                R = R @ j.origin_rot
                axes.append(R @ j.axis)
                origins.append(p)
                R = R @ rotation_about(j.axis, qa[..., self._offsets[i] + k])
            p_tip = p + R @ f.tip_pos
            Rs[..., i, :, :] = R @ f.tip_rot
            ps[..., i, :] = p_tip
            for k, (a, o) in enumerate(zip(axes, origins)):
                col = self._offsets[i] + k
                Jfull[..., i, :3, col] = np.cross(a, p_tip - o)
                Jfull[..., i, 3:, col] = a
        return Rs, ps, Jfull @ self.coupling_matrix

    def tip_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip poses ``R_world_tip (…, n, 3, 3)``, ``p_world_tip (…, n, 3)`` (m)."""
        R, p, _ = self.kinematics(q)
        return R, p

    def tip_jacobians(self, q: np.ndarray) -> np.ndarray:
        """``LOCAL_WORLD_ALIGNED`` tip Jacobians ``(…, n, 6, nq)`` with respect to the independent joints."""
        return self.kinematics(q)[2]

    # ---- inverse kinematics ----------------------------------------------------------------------
    def inverse_kinematics(
        self,
        targets: np.ndarray,
        q0: np.ndarray,
        points_tip: np.ndarray | None = None,
        *,
        tol: float = 1e-12,
        max_iter: int = 100,
        damping: float = 1e-9,
    ) -> np.ndarray:
        """Joint angles ``(nq,)`` placing points fixed to the tips at world targets (Gauss–Newton).

        ``targets (n, 3)`` world positions (m), one per finger (rows of NaN: finger unconstrained);
        ``points_tip (n, 3)`` the points in tip coordinates (default: the tip origins). Starting from
        ``q0 (nq,)``, a damped Gauss–Newton iteration minimises the squared position errors (minimum-norm
        steps when the problem is under-determined). Raises :class:`~kincontact.errors.InputError` for bad
        shapes and :class:`~kincontact.errors.ModelError` if the targets are not reached to ``tol`` (m).
        """
        q = self.check_q(q0, "q0").astype(float).copy()
        if q.ndim != 1:
            raise InputError(f"q0: expected shape ({self.nq},), got {q.shape}")
        tg = as_array(targets, "targets", (self.n, 3), finite=False)
        pts = np.zeros((self.n, 3)) if points_tip is None else as_array(points_tip, "points_tip", (self.n, 3))
        use = np.all(np.isfinite(tg), axis=1)
        err = np.inf
        for _ in range(max_iter):
            R, p, J = self.kinematics(q)
            d = np.einsum("fij,fj->fi", R, pts)
            c = p + d
            r = (tg - c)[use].reshape(-1)
            err = float(np.max(np.abs(r))) if r.size else 0.0
            if err < tol:
                return q
            Jp = (J[:, :3, :] - np.einsum("fij,fjk->fik", skew(d), J[:, 3:, :]))[use].reshape(-1, self.nq)
            H = Jp @ Jp.T + damping * np.eye(len(r))
            q = q + Jp.T @ np.linalg.solve(H, r)
        raise ModelError(f"inverse_kinematics: targets not reached (max error {err:.3e} m after {max_iter} iterations)")

    # ---- export ----------------------------------------------------------------------------------
    def to_urdf(self) -> str:
        """The hand as a URDF string with identical kinematics.

        Root link ``palm`` (the hand/world frame). Per finger: a fixed joint ``{finger}_base`` from ``palm``
        to link ``{finger}_base_link``; one revolute joint per :class:`Joint` (same name, ``<origin>`` =
        the joint's origin transform, ``<axis>``, ``<limit>``) with child link ``{joint}_link``; coupled
        joints carry ``<mimic joint= multiplier= offset=>``; the tip frame is a fixed joint
        ``{tip}_joint`` to a link named after the tip frame (e.g. ``thumb_tip``) whose collision geometry is
        the tip sphere (URDF has no ellipsoid or capsule primitive: other tip surfaces are left out and
        must be given to the loader).

        Exactness: numbers are written with Python's ``repr`` (the shortest decimal that reads back as the
        same float); rotations are written as URDF ``rpy`` (``R = Rz(yaw) Ry(pitch) Rx(roll)``) by
        :func:`kincontact.rotations.matrix_to_rpy`, and every conversion is checked by the round trip to 1e-14 (a
        :class:`~kincontact.errors.ModelError` otherwise). Parsers recompute the matrices from the angles,
        so poses agree with this class to a few 1e-16.
        """
        L = ['<?xml version="1.0"?>', f'<robot name="{self.name}">', '  <link name="palm"/>']

        def origin(R, p):
            rpy = matrix_to_rpy(R)
            err = np.max(np.abs(rpy_to_matrix(rpy) - R))
            if err > 1e-14:
                raise ModelError(f"to_urdf: rotation not representable as rpy to 1e-14 (error {err:.1e})")
            return f'<origin xyz="{_vec(p)}" rpy="{_vec(rpy)}"/>'

        for f in self.fingers:
            base_link = f"{f.name}_base_link"
            L.append(f'  <link name="{base_link}"/>')
            L.append(f'  <joint name="{f.name}_base" type="fixed">')
            L.append(f'    <parent link="palm"/>\n    <child link="{base_link}"/>')
            L.append(f"    {origin(f.base_rot, f.base_pos)}")
            L.append("  </joint>")
            parent = base_link
            for j in f.joints:
                child = f"{j.name}_link"
                L.append(f'  <link name="{child}">')
                L.append('    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>')
                L.append("  </link>")
                L.append(f'  <joint name="{j.name}" type="revolute">')
                L.append(f'    <parent link="{parent}"/>\n    <child link="{child}"/>')
                L.append(f"    {origin(j.origin_rot, j.origin_pos)}")
                L.append(f'    <axis xyz="{_vec(j.axis)}"/>')
                L.append(f'    <limit lower="{_fmt(j.lower)}" upper="{_fmt(j.upper)}" effort="10" velocity="10"/>')
                if j.name in self.couplings:
                    c = self.couplings[j.name]
                    L.append(f'    <mimic joint="{c.master}" multiplier="{_fmt(c.ratio)}" offset="{_fmt(c.offset)}"/>')
                L.append("  </joint>")
                parent = child
            L.append(f'  <link name="{f.tip_name}">')
            geo = _urdf_geometry(f.surface)
            if geo:
                L.append(f'    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry>{geo}</geometry></collision>')
            L.append("  </link>")
            L.append(f'  <joint name="{f.tip_name}_joint" type="fixed">')
            L.append(f'    <parent link="{parent}"/>\n    <child link="{f.tip_name}"/>')
            L.append(f"    {origin(f.tip_rot, f.tip_pos)}")
            L.append("  </joint>")
        L.append("</robot>")
        return "\n".join(L) + "\n"

    def to_mjcf(self) -> str:
        """The hand as an MJCF (MuJoCo XML) string with identical kinematics.

        One body per link, nested along each finger: body ``{finger}_base`` at the base pose (fixed), then a
        body ``{joint}_link`` per joint with ``pos``/``quat`` = the joint's origin transform and a hinge
        joint of the same name at the body origin (``axis``, ``range``, ``<compiler angle="radian">``).
        The tip is a fixed child body ``{tip}_body`` at the tip transform carrying the site named after
        the tip frame (e.g. ``thumb_tip``) at its origin and, for sphere/ellipsoid tips, the tip geom
        centred there. Coupled joints are written as ``<equality><joint joint1="coupled" joint2="master"
        polycoef="offset ratio 0 0 0"/>`` (MuJoCo enforces it only softly, in the dynamics: set the
        coupled joints' ``qpos`` yourself for kinematics). Link capsules are visual only (no contacts).

        Exactness: numbers are written with Python's ``repr``; rotations as unit quaternions ``(w, x, y,
        z)`` from :func:`kincontact.rotations.matrix_to_quat_wxyz` (checked by the round trip to 1e-14). MuJoCo normalises
        quaternions, which changes them by at most a rounding error.
        """
        def quat(R):
            qq = matrix_to_quat_wxyz(R)
            err = np.max(np.abs(quat_wxyz_to_matrix(qq) - R))
            if err > 1e-14:
                raise ModelError(f"to_mjcf: quaternion round trip error {err:.1e}")
            return _vec(qq)

        L = [f'<mujoco model="{self.name}">', '  <compiler angle="radian" autolimits="true"/>', "  <worldbody>"]
        for f in self.fingers:
            ind = "    "
            L.append(f'{ind}<body name="{f.name}_base" pos="{_vec(f.base_pos)}" quat="{quat(f.base_rot)}">')
            depth = 1
            for k, j in enumerate(f.joints):
                ind = "    " + "  " * depth
                L.append(f'{ind}<body name="{j.name}_link" pos="{_vec(j.origin_pos)}" quat="{quat(j.origin_rot)}">')
                L.append(f'{ind}  <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>')
                L.append(
                    f'{ind}  <joint name="{j.name}" type="hinge" pos="0 0 0" '
                    f'axis="{_vec(j.axis)}" range="{_fmt(j.lower)} {_fmt(j.upper)}"/>'
                )
                nxt = f.joints[k + 1].origin_pos if k + 1 < len(f.joints) else f.tip_pos
                if np.linalg.norm(nxt) > 1e-9:
                    L.append(f'{ind}  <geom type="capsule" fromto="0 0 0 {_vec(nxt)}" size="0.006" contype="0" conaffinity="0" group="1"/>')
                depth += 1
            ind = "    " + "  " * depth
            L.append(f'{ind}<body name="{f.tip_name}_body" pos="{_vec(f.tip_pos)}" quat="{quat(f.tip_rot)}">')
            geo = _mjcf_geometry(f.surface)
            if geo:
                L.append(f"{ind}  {geo}")
            L.append(f'{ind}  <site name="{f.tip_name}" pos="0 0 0"/>')
            L.append(f"{ind}</body>")
            for d in range(depth - 1, -1, -1):
                L.append("    " + "  " * d + "</body>")
        L.append("  </worldbody>")
        if self.couplings:
            L.append("  <equality>")
            for c in self.couplings.values():
                L.append(f'    <joint joint1="{c.joint}" joint2="{c.master}" polycoef="{_fmt(c.offset)} {_fmt(c.ratio)} 0 0 0"/>')
            L.append("  </equality>")
        L.append("</mujoco>")
        return "\n".join(L) + "\n"

    def __repr__(self):
        return f"ChainHand({self.name!r}, fingers={[f.name for f in self.fingers]}, nq={self.nq})"




def _urdf_geometry(surface: Surface) -> str:
    from ..surfaces import Ellipsoid

    if isinstance(surface, Sphere):
        return f'<sphere radius="{_fmt(surface.radius)}"/>'
    if isinstance(surface, Ellipsoid):  # URDF has no ellipsoid; leave the surface to the user
        return ""
    return ""


def _mjcf_geometry(surface: Surface) -> str:
    from ..surfaces import Capsule, Ellipsoid

    if isinstance(surface, Sphere):
        return f'<geom type="sphere" size="{_fmt(surface.radius)}" pos="0 0 0"/>'
    if isinstance(surface, Ellipsoid):
        return f'<geom type="ellipsoid" size="{_vec(surface.semi_axes)}" pos="0 0 0"/>'
    if isinstance(surface, Capsule) and surface.half_length > 0:
        return f'<geom type="capsule" size="{_fmt(surface.radius)} {_fmt(surface.half_length)}" pos="0 0 0"/>'
    return ""


# ---------------------------------------------------------------------------------------------------
# the built-in DLR-Hand-II-like hand
# ---------------------------------------------------------------------------------------------------
#: link lengths of the built-in hand (m): proximal, middle, distal (distal = up to the tip sphere centre)
DLR_LINKS = (0.055, 0.025, 0.025)
#: fingertip sphere radius of the built-in hand (m)
DLR_TIP_RADIUS = 0.010


def dlr_hand_ii(tip_radius: float = DLR_TIP_RADIUS) -> ChainHand:
    """A DLR-Hand-II-like three-finger hand (thumb, index, middle); the geometry is approximate.

    Hand (= world) frame: the palm lies in the x-y plane, +z is the palm normal pointing to the grasped
    object ("in front of the palm"), the palm centre is the origin. Each finger's base sits on the palm at

    * index ``(+0.015, +0.045, 0)`` m, middle ``(-0.015, +0.045, 0)`` m (side by side, 30 mm apart),
      both pointing along +y when straight;
    * thumb ``(0, -0.045, 0)`` m, pointing along -y, i.e. opposed to index and middle across the palm.

    Every finger has 4 revolute joints / 3 DOF: ``{f}_abd`` (abduction, about the palm normal, at the
    base), ``{f}_flex1`` (proximal flexion, intersecting the abduction axis at the base, as in the DLR
    Hand II), ``{f}_flex2`` (middle flexion, 55 mm further) and ``{f}_flex3`` (distal flexion, 25 mm
    further), coupled 1:1 to ``{f}_flex2`` and not in ``joint_names``. Positive flexion curls the finger
    towards +z (in front of the palm). The tip frame origin is the centre of the tip sphere, 25 mm beyond
    the distal joint; link lengths 55, 25, 25 mm (``DLR_LINKS``). Fingertips: spheres of radius
    ``tip_radius`` (default 10 mm).

    Link and tip frames: +z along the link (out of the fingertip for the tip: the sphere's apex,
    colatitude 0), +x towards the palm side of the finger (the side the finger flexes to; longitude 0),
    +y = z × x, the flexion axis. All joint and tip origin rotations are the identity; the base rotations
    map (x, y, z)_base to (palm normal, sideways, pointing direction).

    Joint limits (rad): abduction ±0.75; flex1 [-0.3, 2.0]; flex2, flex3 [0, 1.9].
    """
    l1, l2, l3 = DLR_LINKS
    r = float(tip_radius)
    ex, ey, ez = np.eye(3)

    def finger(name, base_pos, out):
        out = np.asarray(out, float)
        zb = out  # pointing direction when straight
        xb = ez  # palm side = palm normal when straight
        yb = np.cross(zb, xb)
        Rb = np.stack([xb, yb, zb], axis=1)
        joints = (
            Joint(f"{name}_abd", ex, lower=-0.75, upper=0.75),
            Joint(f"{name}_flex1", ey, lower=-0.3, upper=2.0),
            Joint(f"{name}_flex2", ey, origin_pos=np.array([0.0, 0.0, l1]), lower=0.0, upper=1.9),
            Joint(f"{name}_flex3", ey, origin_pos=np.array([0.0, 0.0, l2]), lower=0.0, upper=1.9),
        )
        return Finger(
            name,
            joints,
            Sphere(r),
            base_rot=Rb,
            base_pos=np.asarray(base_pos, float),
            tip_pos=np.array([0.0, 0.0, l3]),
            couplings=(Coupling(f"{name}_flex3", f"{name}_flex2", 1.0, 0.0),),
        )

    return ChainHand(
        [
            finger("thumb", [0.0, -0.045, 0.0], -ey),
            finger("index", [0.015, 0.045, 0.0], ey),
            finger("middle", [-0.015, 0.045, 0.0], ey),
        ],
        name="dlr_hand_ii_like",
    )
