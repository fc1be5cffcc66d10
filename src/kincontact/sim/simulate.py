"""Kinematic grasp simulator: fingers keeping their contacts on a moving object, with ground truth.

The object moves with a prescribed ``WORLD`` twist ``object_twist_fn(t) -> (v, ω)`` (``v`` is the velocity
of the object point at the world origin, world axes; ``docs/conventions.md``). Every finger keeps its
contact of the chosen type; the joint velocities follow from the contact constraints, the contact
locations on finger and object from Montana's contact equations (:func:`kincontact.contact.rolling_rates`)
with the true curvatures of both bodies. The state (joint angles, object pose, contact location on every
tip and on the object) is integrated with classical RK4 sub-steps between samples; after every sub-step
a Gauss–Newton projection puts the contacts back on the contact manifold (gap and normal error below
1e-12), so the logged ground truth is exact to rounding, not to the integration error.

Contact types (per the table in ``docs/conventions.md``), as constraints on the joint velocities:

* ``rolling_twist``: the finger's material point at the contact moves with the object's material point
  there (3 equations per finger). For 3-DOF fingers this is a square system, solved exactly; near a
  singular configuration of a finger's point Jacobian a :class:`SimulationError` is raised.
* ``rolling`` (adds: no relative spin about the normal) and ``sliding`` (no relative rotation, no
  normal relative velocity): 4 equations per finger. They are solved in the least-squares sense and the
  solution is accepted only if it satisfies every constraint (to 1e-9 relative): for 3-DOF fingers they
  are over-determined and generic object motions raise :class:`SimulationError` (no least-squares
  compromise is ever logged as truth). Fingers with more joints than constraints move with the
  minimum-norm joint velocity.

Public API: :func:`simulate_grasp`, :func:`solve_grasp`, :class:`SensorModel`, :class:`SimulationResult`,
:class:`SegmentedSinusoidalMotion`, :func:`paper_scenario`, :func:`box_scenario`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .._linalg import normalize as _normalize
from .._validate import as_array, check_rotations
from ..contact import ContactType, rolling_rates, skew
from ..errors import InputError, KinContactError
from ..hands.base import Hand
from ..hands.chain import ChainHand, dlr_hand_ii
from ..logs import FingertipLog, JointLog
from ..rotations import exp_so3
from ..scene import Scene
from ..surfaces import Sphere, direction_from_params, params_from_direction, tangent_basis
from .objects import BoxObject, ContactLeftFaceError, GraspObject, SphereObject, check_object

__all__ = [
    "SimulationError",
    "ContactLeftFaceError",
    "SensorModel",
    "SimulationResult",
    "GraspState",
    "SegmentedSinusoidalMotion",
    "simulate_grasp",
    "solve_grasp",
    "paper_scenario",
    "paper_motion",
    "box_scenario",
    "box_grasp",
    "PAPER_U",
]

#: the paper's initial contact parameters (rad): thumb (0, 60°), index (0, 30°), middle (0, 30°)
PAPER_U = np.deg2rad([[0.0, 60.0], [0.0, 30.0], [0.0, 30.0]])


class SimulationError(KinContactError):
    """The simulation cannot continue: singular finger, joint limit, infeasible contact constraints."""



def _polar(R):
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


# ---------------------------------------------------------------------------------------------------
# sensors
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorModel:
    """Joint sensors: what a joint log records of the true joint angles and velocities.

    * ``q_noise_std`` (rad): white Gaussian noise added to every joint angle sample;
    * ``q_quantization`` (rad): quantisation step applied after the noise (``step * round(q / step)``;
      0 = none); it adds a variance of about ``step² / 12``;
    * ``velocity``: ``"measured"`` = true joint velocity plus white Gaussian noise of ``qd_noise_std``
      (rad/s); ``"finite_difference"`` = derived from the *recorded* (noisy, quantised) angles by central
      differences (second-order one-sided differences at the two ends, ``numpy.gradient``).
    """

    q_noise_std: float = 0.0
    q_quantization: float = 0.0
    velocity: str = "measured"
    qd_noise_std: float = 0.0

    def __post_init__(self):
        for name in ("q_noise_std", "q_quantization", "qd_noise_std"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise InputError(f"SensorModel.{name}: expected a number >= 0, got {v!r}") from None
            if not np.isfinite(v) or v < 0:
                raise InputError(f"SensorModel.{name}: expected a number >= 0, got {v!r}")
            object.__setattr__(self, name, v)
        if self.velocity not in ("measured", "finite_difference"):
            raise InputError(f"SensorModel.velocity: expected 'measured' or 'finite_difference', got {self.velocity!r}")

    def measure(self, t: np.ndarray, q: np.ndarray, qd: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Recorded ``(q, qd)`` ``(m, nq)`` for true ``q, qd`` sampled at times ``t (m,)``."""
        qm = q + (rng.standard_normal(q.shape) * self.q_noise_std if self.q_noise_std > 0 else 0.0)
        if self.q_quantization > 0:
            qm = self.q_quantization * np.round(qm / self.q_quantization)
        if self.velocity == "measured":
            qdm = qd + (rng.standard_normal(qd.shape) * self.qd_noise_std if self.qd_noise_std > 0 else 0.0)
        else:
            if len(t) < 3:
                raise InputError("SensorModel: finite-difference velocities need at least 3 samples")
            qdm = np.gradient(qm, t, axis=0, edge_order=2)
        return qm, qdm

    def velocity_variance(self, dt: float) -> float:
        """Approximate variance (rad²/s²) of the recorded joint velocities' error (interior samples).

        ``qd_noise_std²`` for measured velocities; ``(σ_q² + step²/12) / (2 dt²)`` for central differences
        with sample interval ``dt``.
        """
        if self.velocity == "measured":
            return self.qd_noise_std**2
        return (self.q_noise_std**2 + self.q_quantization**2 / 12.0) / (2.0 * dt**2)


# ---------------------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GraspState:
    """A consistent grasp: joint angles, object pose and contacts.

    ``q (nq,)``; ``R_world_obj (3, 3)``, ``p_world_obj (3,)``; ``s (n, 3)`` unit ray directions of the
    contacts on the tips (tip coordinates); ``contact_point_object (n, 3)`` (object coordinates);
    ``patch (n,)`` the object patch (box face) of every contact.
    """

    q: np.ndarray
    R_world_obj: np.ndarray
    p_world_obj: np.ndarray
    s: np.ndarray
    contact_point_object: np.ndarray
    patch: np.ndarray

    @property
    def u(self) -> np.ndarray:
        """Chart parameters ``(n, 2)`` (longitude, colatitude) of the tip contacts (rad)."""
        return params_from_direction(self.s)


@dataclass(frozen=True)
class SimulationResult:
    """Output of :func:`simulate_grasp`.

    ``joint_log``: the recorded joint log (``truth`` holds the ground truth, below); ``fingertip_log``:
    ``hand.fingertip_log(joint_log, joint_cov=..., q_cov=...)`` with the sensor's variances; ``hand``,
    ``obj``, ``contact``, ``sensor``; ``initial``: the :class:`GraspState` at ``t = 0``; ``info``:
    diagnostics (``max_gap`` m, ``max_normal_error``, ``max_slip`` m/s (rolling types), ``max_correction``
    = largest drift correction of the contact points after a sub-step, m; ``max_joint_correction`` rad).

    Ground truth (``truth``; ``m`` samples, ``n`` fingers; world = hand frame):
    ``q``, ``qd`` (m, nq) true joint angles/velocities; ``s`` (m, n, 3) contact ray directions on the
    tips; ``u`` (m, n, 2) their chart parameters; ``contact_point_tip`` (m, n, 3) tip coordinates;
    ``contact_point_world`` (m, n, 3); ``normal_world`` (m, n, 3) the tips' outward normals;
    ``contact_point_object`` (m, n, 3) object coordinates; ``object_rot`` (m, 3, 3) ``R_world_obj``;
    ``object_pos`` (m, 3); ``object_lin_vel`` (m, 3) ``WORLD`` (velocity of the object point at the
    world origin); ``object_ang_vel`` (m, 3); ``relative_twist`` (m, n, 6) object minus finger material
    velocity at the contact point and relative angular velocity, world axes; ``gap`` (m, n) signed
    distance of the tip contact point from the object surface (> 0: separated).
    """

    joint_log: JointLog
    fingertip_log: FingertipLog
    hand: Hand
    obj: GraspObject
    contact: ContactType
    sensor: SensorModel
    initial: GraspState
    info: dict = field(default_factory=dict)

    @property
    def truth(self) -> dict:
        """The ground-truth arrays (``joint_log.truth``)."""
        return self.joint_log.truth

    @property
    def t(self) -> np.ndarray:
        """Sample times (s)."""
        return self.joint_log.t

    def scene(self, length_scale: float | None = None) -> Scene:
        """The :class:`~kincontact.scene.Scene` of the simulated grasp (tip surfaces, contact type)."""
        return Scene.uniform(self.hand.surfaces, self.contact, names=self.hand.finger_names, length_scale=length_scale)


# ---------------------------------------------------------------------------------------------------
# object motions
# ---------------------------------------------------------------------------------------------------
class SegmentedSinusoidalMotion:
    """Object motion in segments of ``segment_duration`` T (s), one sine period per segment.

    In segment ``k`` (``kT <= t < (k+1)T``) the velocity of the object's reference point ``c`` (e.g. its
    centre; world axes) is ``lin_amp[k] sin(2π (t − kT) / T)`` (m/s) and the angular velocity
    ``ang_amp[k] sin(2π (t − kT) / T)`` (rad/s, world axes); the motion stops after the last segment. The
    velocities are continuous and ``c`` returns to its start after every segment. ``c(t)`` is known in
    closed form, so the ``WORLD`` twist ``(v, ω)`` with ``v = ċ − ω × c(t)`` (the velocity of the object
    point at the world origin) is exact. Call the object to get that twist ``(6,)``.
    """

    def __init__(self, lin_amp, ang_amp, segment_duration: float, center0):
        self.lin_amp = as_array(lin_amp, "lin_amp", (None, 3))
        self.ang_amp = as_array(ang_amp, "ang_amp", (len(self.lin_amp), 3))
        T = float(segment_duration)
        if not np.isfinite(T) or T <= 0:
            raise InputError(f"segment_duration: expected a positive number, got {segment_duration!r}")
        self.T = T
        self.center0 = as_array(center0, "center0", (3,))

    @property
    def duration(self) -> float:
        """Total duration (s)."""
        return self.T * len(self.lin_amp)

    def _phase(self, t):
        k = int(np.floor(t / self.T))
        if t < 0 or k >= len(self.lin_amp):
            return None, 0.0
        return k, 2 * np.pi * (t - k * self.T) / self.T

    def center(self, t: float) -> np.ndarray:
        """Position of the reference point at time ``t`` (m)."""
        k, ph = self._phase(float(t))
        if k is None:
            return self.center0.copy()
        return self.center0 + self.lin_amp[k] * self.T / (2 * np.pi) * (1 - np.cos(ph))

    def __call__(self, t: float) -> np.ndarray:
        k, ph = self._phase(float(t))
        if k is None:
            return np.zeros(6)
        vc = self.lin_amp[k] * np.sin(ph)
        w = self.ang_amp[k] * np.sin(ph)
        return np.concatenate([vc - np.cross(w, self.center(t)), w])


# ---------------------------------------------------------------------------------------------------
# contact geometry
# ---------------------------------------------------------------------------------------------------
def _kin(hand: Hand, q):
    if hasattr(hand, "kinematics"):
        return getattr(hand, "kinematics")(q)
    R, p = hand.tip_poses(q)
    return R, p, hand.tip_jacobians(q)


def _finger_cols(hand: Hand, J):
    """Per finger, the joints that move its tip (non-zero Jacobian columns at this configuration)."""
    if isinstance(hand, ChainHand):
        return [hand.finger_joints(i) for i in range(hand.n)]
    return [list(np.flatnonzero(np.any(np.abs(J[i]) > 0, axis=0))) for i in range(J.shape[0])]


class _Geometry:
    """Contact quantities of a state (world axes unless noted)."""

    def __init__(self, hand, obj, q, Ro, po, s, co, patch):
        self.R, self.p, self.J = _kin(hand, q)
        n = hand.n
        self.s = _normalize(s)
        self.pt = np.empty((n, 3))
        self.nt = np.empty((n, 3))
        self.St = np.empty((n, 3, 3))
        self.Jf = np.empty((n, 3, 3))
        for i, surf in enumerate(hand.surfaces):
            self.pt[i] = surf.point(self.s[i])
            self.nt[i] = surf.normal(self.pt[i])
            self.St[i] = surf.shape_operator(self.pt[i])
            self.Jf[i] = surf.point_jacobian(self.s[i])
        self.co = np.stack([obj.project(co[i], patch[i]) for i in range(n)])
        self.no = np.stack([obj.normal(self.co[i], patch[i]) for i in range(n)])
        self.So = np.stack([obj.shape_operator(self.co[i], patch[i]) for i in range(n)])
        self.Ro, self.po = Ro, po
        self.d = np.einsum("fij,fj->fi", self.R, self.pt)  # contact point − tip origin
        self.cf = self.p + self.d
        self.nf = np.einsum("fij,fj->fi", self.R, self.nt)
        self.cow = po + self.co @ Ro.T
        self.now = self.no @ Ro.T
        self.Jp = self.J[:, :3, :] - np.einsum("fij,fjk->fik", skew(self.d), self.J[:, 3:, :])
        self.Jw = self.J[:, 3:, :]

    def residual(self):
        En = tangent_basis(self.nf)  # (n, 3, 2)
        r1 = self.cf - self.cow
        r2 = np.einsum("fia,fi->fa", En, self.nf + self.now)
        return np.concatenate([r1, r2], axis=1), En

    def gap(self, obj):
        return obj.signed_distance((self.cf - self.po) @ self.Ro)


def _project_contacts(hand, obj, q, Ro, po, s, co, patch, *, free_s=True, free_o=True, free_q=False, free_pose=False,
                      tol=1e-13, max_iter=30, where="contact"):
    """Gauss–Newton projection onto the contact manifold: touching points with opposite normals.

    Unknowns (minimum-norm steps in column-equilibrated variables): tangent moves of the tip contacts
    (``free_s``), of the object contacts (``free_o``), joint angles (``free_q``) and the object pose
    (``free_pose``). Returns ``(q, Ro, po, s, co, max_residual)``.
    """
    n = hand.n
    q, Ro, po, s, co = np.array(q, float), np.array(Ro, float), np.array(po, float), _normalize(np.array(s, float)), np.array(co, float)
    co = np.stack([obj.project(co[i], patch[i]) for i in range(n)])
    err = np.inf
    for it in range(max_iter):
        g = _Geometry(hand, obj, q, Ro, po, s, co, patch)
        r, En = g.residual()
        scale = np.array([1.0, 1.0, 1.0, obj.size, obj.size])  # normal residuals weighed by a length
        err = float(np.max(np.abs(r * scale)))
        if err < tol:
            break
        blocks = []
        names = []
        Es = tangent_basis(g.s)  # tip coordinates, (n, 3, 2)
        To = tangent_basis(g.no)  # object coordinates
        if free_s:
            # dc_f = R Jf Es δs ; dn_f = R St Jf Es δs
            dp = np.einsum("fij,fjk->fik", g.Jf, Es)
            dcf = np.einsum("fij,fjk->fik", g.R, dp)
            dnf = np.einsum("fij,fjk,fkl->fil", g.R, g.St, dp)
            B = np.zeros((n, 5, n, 2))
            for i in range(n):
                B[i, :3, i] = dcf[i]
                B[i, 3:, i] = En[i].T @ dnf[i]
            blocks.append(B.reshape(5 * n, 2 * n))
            names.append("s")
        if free_o:
            dco = np.einsum("ij,fjk->fik", Ro, To)
            dno = np.einsum("ij,fjk,fkl->fil", Ro, g.So, To)
            B = np.zeros((n, 5, n, 2))
            for i in range(n):
                B[i, :3, i] = -dco[i]
                B[i, 3:, i] = En[i].T @ dno[i]
            blocks.append(B.reshape(5 * n, 2 * n))
            names.append("o")
        if free_q:
            dnf_q = -np.einsum("fij,fjk->fik", skew(g.nf), g.Jw)
            B = np.concatenate([g.Jp, np.einsum("fia,fik->fak", En, dnf_q)], axis=1)
            blocks.append(B.reshape(5 * n, hand.nq))
            names.append("q")
        if free_pose:
            # object moved by δp (world) and δθ (world, about the world origin after the shift of p)
            B = np.zeros((n, 5, 6))
            for i in range(n):
                B[i, :3, :3] = -np.eye(3)
                B[i, :3, 3:] = skew(g.cow[i] - po)  # −δθ × (c − p) = [c − p]× δθ
                B[i, 3:, 3:] = En[i].T @ (-skew(g.now[i]))
            blocks.append(B.reshape(5 * n, 6))
            names.append("pose")
        A = np.concatenate(blocks, axis=1) * np.tile(scale, n)[:, None]
        cn = np.linalg.norm(A, axis=0)
        cn[cn == 0] = 1.0
        x = np.linalg.lstsq(A / cn, -(r * scale).reshape(-1), rcond=None)[0] / cn
        k = 0
        for nm in names:
            if nm == "s":
                ds = x[k : k + 2 * n].reshape(n, 2)
                s = _normalize(g.s + np.einsum("fia,fa->fi", Es, ds))
                k += 2 * n
            elif nm == "o":
                do = x[k : k + 2 * n].reshape(n, 2)
                co = np.stack([obj.project(g.co[i] + To[i] @ do[i], patch[i]) for i in range(n)])
                k += 2 * n
            elif nm == "q":
                q = q + x[k : k + hand.nq]
                k += hand.nq
            else:
                dp, dth = x[k : k + 3], x[k + 3 : k + 6]
                Ro = exp_so3(dth) @ Ro
                po = po + dp
                k += 6
    return q, Ro, po, s, co, err


def solve_grasp(
    hand: Hand,
    obj: GraspObject,
    s_tip: np.ndarray,
    q_guess: np.ndarray,
    object_pose_guess: tuple[np.ndarray, np.ndarray],
    *,
    fix_object: bool = False,
    object_points: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 50,
) -> GraspState:
    """Joint angles and object pose that put the tip contacts at given tip locations (Gauss–Newton).

    ``s_tip (n, 3)`` unit ray directions (tip coordinates) of the wanted contacts (use
    :func:`kincontact.surfaces.direction_from_params` for chart parameters). Unknowns: the joint angles,
    the object pose (unless ``fix_object``) and the contact points on the object; equations per finger:
    the tip contact point equals the object contact point and the tip normal is opposite to the object
    normal. The problem is under-determined in general (e.g. 9 joints + 6 pose + 6 object-contact
    unknowns for 15 equations); minimum-norm steps from ``q_guess`` and ``object_pose_guess = (R, p)``
    give the solution near the guess. The initial object contact of each finger is the object point whose
    normal is opposite to the tip normal (for a box: on the face whose normal is closest). With
    ``object_points (n, 3)`` (object coordinates, on the surface) the object contacts are prescribed too
    and only ``q`` and the object pose are solved for (square for 3-DOF fingers; use it for boxes, whose
    face contacts would otherwise slide off the faces). Raises
    :class:`SimulationError` if the equations are not met to ``tol`` or the joints leave their limits.
    """
    check_object(obj)
    q = hand.check_q(q_guess, "q_guess")
    if q.shape != (hand.nq,):
        raise InputError(f"q_guess: expected shape ({hand.nq},), got {q.shape}")
    Ro, po = _check_pose(object_pose_guess, "object_pose_guess")
    s = as_array(s_tip, "s_tip", (hand.n, 3))
    if np.any(np.abs(np.linalg.norm(s, axis=1) - 1) > 1e-6):
        raise InputError("s_tip: ray directions must be unit vectors")
    s = _normalize(s)
    R, p, _ = _kin(hand, q)
    pt = np.stack([surf.point(s[i]) for i, surf in enumerate(hand.surfaces)])
    nt = np.stack([surf.normal(pt[i]) for i, surf in enumerate(hand.surfaces)])
    cf = p + np.einsum("fij,fj->fi", R, pt)
    nf = np.einsum("fij,fj->fi", R, nt)
    if object_points is None:
        co = obj.point_with_normal(-nf @ Ro, near=(cf - po) @ Ro)
    else:
        co = as_array(object_points, "object_points", (hand.n, 3))
    patch = obj.patch_of(co)
    if object_points is not None:
        co = np.stack([obj.project(co[i], patch[i]) for i in range(hand.n)])
        if np.max(np.abs(co - object_points)) > 1e-9:
            raise InputError("object_points: points must lie on the object's surface (object coordinates)")
    q, Ro, po, s2, co, err = _project_contacts(
        hand, obj, q, Ro, po, s, co, patch, free_s=False, free_o=object_points is None, free_q=True,
        free_pose=not fix_object, tol=tol, max_iter=max_iter
    )
    if err > max(tol, 1e-11):
        raise SimulationError(
            f"solve_grasp: contact equations not met (residual {err:.2e} m after {max_iter} iterations); try another guess"
        )
    if isinstance(hand, ChainHand) and not hand.within_limits(q):
        bad = [nm for nm, v, lo, hi in zip(hand.all_joint_names, hand.full_q(q), hand.all_lower, hand.all_upper) if not lo <= v <= hi]
        raise SimulationError(f"solve_grasp: the solution puts joint(s) {bad} beyond their limits; try another guess")
    obj.check_patch(co, patch, "solve_grasp")
    return GraspState(q, Ro, po, s2, co, patch)


def _check_pose(pose, name):
    try:
        R, p = pose
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a pair (R (3, 3), p (3,))") from None
    R = as_array(R, f"{name} R", (3, 3))
    check_rotations(R, f"{name} R")
    return _polar(R), as_array(p, f"{name} p", (3,)).copy()


# ---------------------------------------------------------------------------------------------------
# the simulator
# ---------------------------------------------------------------------------------------------------
class _Dynamics:
    def __init__(self, hand, obj, ctype, twist_fn, patch, singular_tol, finger_cols):
        self.hand, self.obj, self.ctype, self.twist_fn = hand, obj, ctype, twist_fn
        self.patch, self.singular_tol, self.cols = patch, singular_tol, finger_cols
        self.L = float(np.mean([s.size for s in hand.surfaces]))

    def twist(self, t):
        V = np.asarray(self.twist_fn(t), dtype=float)
        if V.shape != (6,) or not np.all(np.isfinite(V)):
            raise InputError(f"object_twist_fn({t:g}): expected a finite array of shape (6,), got {V.shape}")
        return V[:3], V[3:]

    def qdot(self, t, g: _Geometry):
        """Joint velocities and the relative twist at the contacts for state geometry ``g``."""
        v0, w = self.twist(t)
        n, nq = self.hand.n, self.hand.nq
        vc = v0 + np.cross(w, g.cf)  # object material velocity at the contacts
        rows, rhs = [], []
        for i in range(n):
            if self.ctype is ContactType.ROLLING_TWIST or self.ctype is ContactType.ROLLING:
                rows.append(g.Jp[i])
                rhs.append(vc[i])
                cols = self.cols[i]
                if len(cols) >= 3:
                    sv = np.linalg.svd(g.Jp[i][:, cols], compute_uv=False)
                    if sv[-1] < self.singular_tol * sv[0]:
                        raise SimulationError(
                            f"t = {t:.4f} s: finger {self.hand.finger_names[i]!r} is near a singular configuration "
                            f"(contact-point Jacobian singular values {np.array2string(sv, precision=3)} m/rad, ratio "
                            f"{sv[-1] / sv[0]:.1e} < singular_tol {self.singular_tol:g}); use a smaller object motion or another grasp"
                        )
                if self.ctype is ContactType.ROLLING:
                    rows.append(self.L * (g.nf[i] @ g.Jw[i])[None])
                    rhs.append(self.L * np.array([g.nf[i] @ w]))
            else:  # sliding
                rows.append((g.nf[i] @ g.Jp[i])[None])
                rhs.append(np.array([g.nf[i] @ vc[i]]))
                rows.append(self.L * g.Jw[i])
                rhs.append(self.L * w)
        A = np.concatenate(rows, axis=0)
        b = np.concatenate(rhs)
        qd, *_ = np.linalg.lstsq(A, b, rcond=None)
        res = A @ qd - b
        scale = max(float(np.max(np.abs(b))), 1e-12 * self.L) if b.size else 1.0
        if np.max(np.abs(res)) > 1e-9 * scale + 1e-15:
            raise SimulationError(
                f"t = {t:.4f} s: contact type {self.ctype.value!r} cannot be kept: the {A.shape[0]} constraint(s) on the "
                f"{nq} joint velocities have no exact solution (residual {np.max(np.abs(res)):.2e}); with 3-DOF fingers "
                "'rolling' and 'sliding' (4 constraints per finger) are feasible only for special object motions: "
                "use contact='rolling_twist'"
            )
        vt = np.einsum("fij,j->fi", g.Jp, qd)
        wt = np.einsum("fij,j->fi", g.Jw, qd)
        return qd, vc - vt, w - wt, v0, w

    def deriv(self, t, q, Ro, po, s, co):
        g = _Geometry(self.hand, self.obj, q, Ro, po, s, co, self.patch)
        qd, v_rel, w_rel, v0, w = self.qdot(t, g)
        Sf = np.einsum("fij,fjk,flk->fil", g.R, g.St, g.R)
        So = np.einsum("ij,fjk,lk->fil", Ro, g.So, Ro)
        cdf, cdo = rolling_rates(Sf, So, g.nf, v_rel, w_rel)
        pdot_tip = np.einsum("fji,fj->fi", g.R, cdf)
        rho = np.linalg.norm(g.pt, axis=1, keepdims=True)
        sdot = (pdot_tip - np.sum(pdot_tip * g.s, axis=1, keepdims=True) * g.s) / rho
        codot = cdo @ Ro
        Rdot = skew(w) @ Ro
        pdot = v0 + np.cross(w, po)
        return (qd, Rdot, pdot, sdot, codot), (g, qd, v_rel, w_rel, v0, w)


def simulate_grasp(
    hand: Hand,
    obj: GraspObject,
    q0: np.ndarray,
    object_pose0: tuple[np.ndarray, np.ndarray],
    object_twist_fn: Callable[[float], np.ndarray],
    t_end: float,
    dt_sample: float = 0.025,
    *,
    contact: ContactType | str = ContactType.ROLLING_TWIST,
    substeps: int = 4,
    sensor: SensorModel | None = None,
    rng: np.random.Generator | int | None = None,
    contacts0: np.ndarray | None = None,
    singular_tol: float = 1e-3,
    check_limits: bool = True,
    progress: bool = True,
) -> SimulationResult:
    """Simulate a hand holding ``obj`` while the object follows a prescribed motion.

    Parameters
    ----------
    hand : a :class:`~kincontact.hands.base.Hand` (e.g. :func:`kincontact.hands.chain.dlr_hand_ii`); only its tip
        poses, tip Jacobians and tip surfaces are used.
    obj : the object (:mod:`kincontact.sim.objects`).
    q0 : ``(nq,)`` initial joint angles; with ``object_pose0 = (R_world_obj, p_world_obj)`` every tip must
        touch the object (gap below 1e-8 m; build such a pair with :func:`solve_grasp`). Small residual
        gaps are removed by adjusting ``q0``.
    object_twist_fn : ``t -> (6,)`` the object's ``WORLD`` twist (v, ω): ``v`` is the velocity of the
        object point at the world origin (m/s), ω the angular velocity (rad/s), world axes.
    t_end, dt_sample : duration and sample interval (s); samples at ``k * dt_sample``, ``k = 0 …
        round(t_end / dt_sample)``.
    contact : contact type of every finger (``rolling_twist`` default; see the module docstring).
    substeps : RK4 steps per sample interval (each followed by the drift correction).
    sensor : :class:`SensorModel` for the recorded joint log (default: noise-free, measured velocities).
    rng : generator or seed for the sensor noise.
    contacts0 : optional ``(n, 3)`` seed ray directions of the initial tip contacts (default: the tip
        point facing the object's origin).
    singular_tol : a finger's contact-point Jacobian with singular-value ratio below this raises.
    check_limits : raise :class:`SimulationError` when a joint of a :class:`~kincontact.hands.chain.ChainHand`
        leaves its limits.
    progress : show a tqdm progress bar.

    Returns a :class:`SimulationResult`. Raises :class:`~kincontact.errors.InputError` for malformed
    input, :class:`SimulationError` (singularity, joint limits, infeasible contact type) and
    :class:`~kincontact.sim.objects.ContactLeftFaceError` (a box contact reaching an edge).
    """
    if not isinstance(hand, Hand):
        raise InputError(f"hand: expected a kincontact Hand, got {type(hand).__name__}")
    check_object(obj)
    ctype = ContactType.parse(contact, "simulate_grasp contact")
    q = hand.check_q(q0, "q0")
    if q.shape != (hand.nq,):
        raise InputError(f"q0: expected shape ({hand.nq},), got {q.shape}")
    Ro, po = _check_pose(object_pose0, "object_pose0")
    if not callable(object_twist_fn):
        raise InputError(f"object_twist_fn: expected a callable t -> (6,) WORLD twist, got {type(object_twist_fn).__name__}")
    try:
        t_end, dt = float(t_end), float(dt_sample)
    except (TypeError, ValueError):
        raise InputError(f"t_end, dt_sample: expected numbers, got {t_end!r}, {dt_sample!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"dt_sample: expected a positive number, got {dt_sample!r}")
    if not (np.isfinite(t_end) and t_end >= dt):
        raise InputError(f"t_end: expected a number >= dt_sample ({dt:g} s), got {t_end!r}")
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise InputError(f"substeps: expected an integer >= 1, got {substeps!r}")
    if not (0 < float(singular_tol) < 1):
        raise InputError(f"singular_tol: expected a number in (0, 1), got {singular_tol!r}")
    sensor = SensorModel() if sensor is None else sensor
    if not isinstance(sensor, SensorModel):
        raise InputError(f"sensor: expected a SensorModel, got {type(sensor).__name__}")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    n = hand.n

    # ---- initial contacts
    R, p, J = _kin(hand, q)
    if contacts0 is None:
        dirs = _normalize(np.einsum("fji,fj->fi", R, po - p))
        s = np.stack([surf.support_direction(dirs[i]) for i, surf in enumerate(hand.surfaces)])
    else:
        s = _normalize(as_array(contacts0, "contacts0", (n, 3)))
    pt = np.stack([surf.point(s[i]) for i, surf in enumerate(hand.surfaces)])
    nt = np.stack([surf.normal(pt[i]) for i, surf in enumerate(hand.surfaces)])
    cf = p + np.einsum("fij,fj->fi", R, pt)
    nf = np.einsum("fij,fj->fi", R, nt)
    co = obj.point_with_normal(-nf @ Ro, near=(cf - po) @ Ro)
    patch = obj.patch_of(co)
    q, Ro, po, s, co, err = _project_contacts(hand, obj, q, Ro, po, s, co, patch, free_s=True, free_o=True, free_q=False)
    g = _Geometry(hand, obj, q, Ro, po, s, co, patch)
    gap0 = g.gap(obj)
    if err > 1e-8 or np.any(np.abs(gap0) > 1e-8):
        worst = int(np.argmax(np.abs(gap0)))
        raise InputError(
            f"q0/object_pose0: finger {hand.finger_names[worst]!r} does not touch the object (gap {gap0[worst] * 1e3:.4g} mm, "
            f"contact residual {err:.2e}); build a consistent initial grasp with kincontact.sim.simulate.solve_grasp"
        )
    q, Ro, po, s, co, err = _project_contacts(hand, obj, q, Ro, po, s, co, patch, free_q=True)
    obj.check_patch(co, patch, "initial contact")
    initial = GraspState(q.copy(), Ro.copy(), po.copy(), s.copy(), co.copy(), patch.copy())

    dyn = _Dynamics(hand, obj, ctype, object_twist_fn, patch, float(singular_tol), _finger_cols(hand, J))
    m = int(round(t_end / dt)) + 1
    times = np.arange(m) * dt
    h = dt / substeps
    nq = hand.nq
    rec = {k: [] for k in ("q", "qd", "s", "cpt", "cpw", "nw", "cpo", "Ro", "po", "v", "w", "vrel", "gap", "nerr")}
    info = {"max_correction": 0.0, "max_joint_correction": 0.0}
    limited = check_limits and isinstance(hand, ChainHand)

    def record(t):
        _, (g, qd, v_rel, w_rel, v0, w) = dyn.deriv(t, q, Ro, po, s, co)
        rec["q"].append(q.copy())
        rec["qd"].append(qd)
        rec["s"].append(g.s.copy())
        rec["cpt"].append(g.pt.copy())
        rec["cpw"].append(g.cf.copy())
        rec["nw"].append(g.nf.copy())
        rec["cpo"].append(g.co.copy())
        rec["Ro"].append(Ro.copy())
        rec["po"].append(po.copy())
        rec["v"].append(v0)
        rec["w"].append(w)
        rec["vrel"].append(np.concatenate([v_rel, w_rel], axis=1))
        rec["gap"].append(g.gap(obj))
        rec["nerr"].append(np.linalg.norm(g.nf + g.now, axis=1))

    from tqdm.auto import tqdm

    record(0.0)
    # disable=None: no bar when stderr is not a terminal
    bar = tqdm(total=m - 1, desc="simulate_grasp", unit="sample", disable=None if progress else True, leave=False)
    try:
        for k in range(1, m):
            for j in range(substeps):
                t = times[k - 1] + j * h
                x = (q, Ro, po, s, co)

                def add(a, b, c):
                    return tuple(ai + c * bi for ai, bi in zip(a, b))

                k1, _ = dyn.deriv(t, *x)
                k2, _ = dyn.deriv(t + h / 2, *add(x, k1, h / 2))
                k3, _ = dyn.deriv(t + h / 2, *add(x, k2, h / 2))
                k4, _ = dyn.deriv(t + h, *add(x, k3, h))
                xn = tuple(xi + h / 6 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4))
                qn, Rn, pn, sn, con = xn
                Rn = _polar(Rn)
                sn = _normalize(sn)
                g_pred = _Geometry(hand, obj, qn, Rn, pn, sn, con, patch)
                q2, Ro, po, s2, co2, err = _project_contacts(hand, obj, qn, Rn, pn, sn, con, patch, free_q=True)
                g_new = _Geometry(hand, obj, q2, Ro, po, s2, co2, patch)
                info["max_correction"] = max(info["max_correction"], float(np.max(np.linalg.norm(g_new.cf - g_pred.cf, axis=1))),
                                             float(np.max(np.linalg.norm(g_new.cow - g_pred.cow, axis=1))))
                info["max_joint_correction"] = max(info["max_joint_correction"], float(np.max(np.abs(q2 - qn))))
                q, s, co = q2, s2, co2
                tn = t + h
                try:
                    obj.check_patch(co, patch, f"t = {tn:.4f} s")
                except ContactLeftFaceError as exc:
                    raise ContactLeftFaceError(f"{exc} (finger contacts {list(hand.finger_names)})") from None
                if limited and isinstance(hand, ChainHand) and not hand.within_limits(q):
                    qa = hand.full_q(q)
                    bad = [
                        f"{nm} = {v:.3f} rad not in [{lo:g}, {hi:g}]"
                        for nm, v, lo, hi in zip(hand.all_joint_names, qa, hand.all_lower, hand.all_upper)
                        if not lo <= v <= hi
                    ]
                    raise SimulationError(
                        f"t = {tn:.4f} s: joint limit reached: {'; '.join(bad)}; use a smaller object motion or another grasp"
                    )
            record(times[k])
            bar.update(1)
    finally:
        bar.close()

    A = {k: np.asarray(v) for k, v in rec.items()}
    truth = {
        "q": A["q"],
        "qd": A["qd"],
        "s": A["s"],
        "u": params_from_direction(A["s"]),
        "contact_point_tip": A["cpt"],
        "contact_point_world": A["cpw"],
        "normal_world": A["nw"],
        "contact_point_object": A["cpo"],
        "object_rot": A["Ro"],
        "object_pos": A["po"],
        "object_lin_vel": A["v"],
        "object_ang_vel": A["w"],
        "relative_twist": A["vrel"],
        "gap": A["gap"],
    }
    info["max_gap"] = float(np.max(np.abs(A["gap"])))
    info["max_normal_error"] = float(np.max(A["nerr"]))
    if ctype is not ContactType.SLIDING:
        info["max_slip"] = float(np.max(np.linalg.norm(A["vrel"][..., :3], axis=-1)))
    qm, qdm = sensor.measure(times, A["q"], A["qd"], rng)
    jlog = JointLog(times, hand.joint_names, qm, qdm, truth)
    var = sensor.velocity_variance(dt)
    qvar = sensor.q_noise_std**2 + sensor.q_quantization**2 / 12.0
    flog = hand.fingertip_log(jlog, joint_cov=np.full(nq, var) if var > 0 else None, q_cov=np.full(nq, qvar) if qvar > 0 else None)
    return SimulationResult(jlog, flog, hand, obj, ctype, sensor, initial, info)


# ---------------------------------------------------------------------------------------------------
# scenarios
# ---------------------------------------------------------------------------------------------------
#: joint angles (rad) near the paper grasp of a 35 mm sphere with the built-in hand (a solver seed)
_PAPER_Q_GUESS = np.deg2rad([0.0, 66.0, 48.0, -18.0, 58.0, 59.0, 18.0, 58.0, 59.0])
_PAPER_CENTRE = np.array([0.0, 0.0, 0.05])


def paper_motion(center0, scale: float = 1.0) -> SegmentedSinusoidalMotion:
    """The object motion of :func:`paper_scenario`: four 7.5 s segments, one sine period (1/7.5 Hz) each.

    Amplitudes (multiplied by ``scale``) of the angular velocity (rad/s) and of the velocity of the object
    centre (m/s), world = hand axes (x across the palm, y from the thumb towards the fingers, z the palm
    normal):

    1. ω = (0.12, 0, 0), v = (0, 0, 4) mm/s (rolls the contacts across latitudes);
    2. ω = (0, 0.06, 0), v = (0, -4, 0) mm/s;
    3. ω = (0, 0, 0.06) (twist about the palm normal), v = (0, 0, -4) mm/s;
    4. ω = (0.08, -0.04, 0.04), v = (1, 3, 3) mm/s.

    The contacts roll by up to ~30° in colatitude and ~40° in longitude. The angular amplitudes are
    smaller than the paper's figure suggests because rolling amplifies them (the tip turns against the
    object) and because sideways motions are carried by the abduction joints, whose lever (the
    horizontal distance of a contact from the abduction axis, ~15-20 mm) is short; larger amplitudes
    drive index and middle towards singular configurations or their abduction limits.
    """
    lin = np.array([[0, 0, 4], [0, -4, 0], [0, 0, -4], [1, 3, 3]], dtype=float) * 1e-3
    ang = np.array([[0.12, 0, 0], [0, 0.06, 0], [0, 0, 0.06], [0.08, -0.04, 0.04]], dtype=float)
    return SegmentedSinusoidalMotion(lin * scale, ang * scale, 7.5, center0)


def _default_sensor(noise, velocity):
    noise = float(noise)
    if not np.isfinite(noise) or noise < 0:
        raise InputError(f"noise: expected a number >= 0, got {noise!r}")
    return SensorModel(q_noise_std=noise, velocity=velocity, qd_noise_std=noise if velocity == "measured" else 0.0)


def paper_scenario(
    noise: float = 0.0,
    seed: int | None = 0,
    *,
    object_radius: float = 0.035,
    t_end: float = 30.0,
    dt_sample: float = 0.025,
    substeps: int = 4,
    motion_scale: float = 1.0,
    velocity: str = "measured",
    sensor: SensorModel | None = None,
    progress: bool = True,
) -> SimulationResult:
    """The paper's experiment (section 5) with the built-in DLR-Hand-II-like hand.

    The hand (:func:`kincontact.hands.chain.dlr_hand_ii`) holds a sphere of ``object_radius`` (m) with
    rolling-with-twist contacts initially at ``u = [0, 60°, 0, 30°, 0, 30°]`` (thumb, index, middle;
    :data:`PAPER_U`). The initial joint angles and object pose solve the contact equations
    (:func:`solve_grasp`, seeded with the object centre at ``(0, 0, 0.05)`` m; the solution has it at
    ``(0, -0.0001, 0.0504)`` m for the default radius; radii of about 30-40 mm work). The object then moves for
    ``t_end`` s (30) with :func:`paper_motion` (four 7.5 s sinusoidal segments, amplitudes times
    ``motion_scale``), sampled every ``dt_sample`` s (25 ms). ``noise`` (rad, and rad/s for measured
    velocities) is the standard deviation of the joint sensors' noise (``velocity``: ``"measured"`` or
    ``"finite_difference"``); ``sensor`` replaces that model. Noise is drawn from ``seed``.
    """
    hand = dlr_hand_ii()
    obj = SphereObject(object_radius)
    s0 = direction_from_params(PAPER_U)
    grasp = solve_grasp(hand, obj, s0, _PAPER_Q_GUESS, (np.eye(3), _PAPER_CENTRE))
    sensor = _default_sensor(noise, velocity) if sensor is None else sensor
    motion = paper_motion(grasp.p_world_obj, motion_scale)
    return simulate_grasp(
        hand, obj, grasp.q, (grasp.R_world_obj, grasp.p_world_obj), motion, t_end, dt_sample,
        contact=ContactType.ROLLING_TWIST, substeps=substeps, sensor=sensor, rng=seed, contacts0=grasp.s, progress=progress,
    )


def box_grasp(hand: ChainHand | None = None, margin: float = 0.01) -> tuple[ChainHand, BoxObject, GraspState]:
    """The initial grasp of :func:`box_scenario`: the built-in hand holding a box on three faces.

    Start from the paper grasp's joint angles (:func:`paper_scenario` at ``t = 0``), lower the middle
    fingertip by 20 mm and move it 10 mm outwards (inverse kinematics), then build the box around the
    tips: tilted by 45° about the hand's x axis (box axes ``x' = x``, ``y' = (y − z)/√2``,
    ``z' = (y + z)/√2``), the thumb touching face −y', the index face +z' (top) and the middle face −x'
    (with the side of its tip), the box extending ``margin`` (m) beyond the other contacts. Every tip
    contact is where the tip normal is opposite to the face normal. Returns ``(hand, box, state)``.
    """
    hand = dlr_hand_ii() if hand is None else hand
    if not all(isinstance(sf, Sphere) for sf in hand.surfaces) or hand.n != 3:
        raise InputError("box_grasp: needs a three-finger hand with spherical fingertips (thumb, index, middle)")
    sphere = solve_grasp(hand, SphereObject(0.035), direction_from_params(PAPER_U), _PAPER_Q_GUESS, (np.eye(3), _PAPER_CENTRE))
    a = np.sqrt(0.5)
    Rb = np.array([[1.0, 0.0, 0.0], [0.0, a, a], [0.0, -a, a]])  # columns x', y', z' in hand axes
    _, p, _ = _kin(hand, sphere.q)
    target = np.full((3, 3), np.nan)
    target[2] = p[2] - 0.02 * Rb[:, 2] - 0.01 * Rb[:, 0]
    q = hand.inverse_kinematics(target, sphere.q)
    R, p, _ = _kin(hand, q)
    n_face = np.stack([-Rb[:, 1], Rb[:, 2], -Rb[:, 0]])  # outward face normals (world): -y', +z', -x'
    r = np.array([sf.radius for sf in hand.surfaces if isinstance(sf, Sphere)])  # all are (checked above)
    b = (p - r[:, None] * n_face) @ Rb  # contact points in box axes (about the world origin)
    lo = np.array([b[2, 0], b[0, 1], min(b[0, 2], b[2, 2]) - margin])
    hi = np.array([max(b[0, 0], b[1, 0]) + margin, max(b[1, 1], b[2, 1]) + margin, b[1, 2]])
    obj = BoxObject((hi - lo) / 2)
    centre_b = (hi + lo) / 2
    co = b - centre_b
    patch = obj.patch_of(co)
    co = np.stack([obj.project(co[i], patch[i]) for i in range(3)])
    obj.check_patch(co, patch, "box_grasp")
    s = _normalize(np.einsum("fji,fj->fi", R, -n_face))
    return hand, obj, GraspState(q, Rb, Rb @ centre_b, s, co, patch)


def box_scenario(
    noise: float = 0.0,
    seed: int | None = 0,
    *,
    t_end: float = 6.0,
    dt_sample: float = 0.025,
    substeps: int = 4,
    motion_scale: float = 1.0,
    velocity: str = "measured",
    sensor: SensorModel | None = None,
    progress: bool = True,
) -> SimulationResult:
    """A shorter scenario with flat object faces (zero object curvature, the paper's dynamic-step case).

    The built-in hand holds the box of :func:`box_grasp` (thumb on face −y', index on +x', middle on
    +z'; rolling with twist) while the box moves for ``t_end`` s (6) in 3 s segments of one sine period:
    ω = (0.1, 0, 0) rad/s with v = (0, 0, 3) mm/s, then ω = (0, 0.05, 0.05) rad/s with v = (0, 3, 0)
    mm/s (velocity of the box centre; amplitudes times ``motion_scale``; motion stops after 6 s). Sampled
    every ``dt_sample`` s; ``noise``, ``velocity``, ``sensor``, ``seed`` as in :func:`paper_scenario`.
    """
    hand, obj, g = box_grasp()
    lin = np.array([[0, 0, 3], [0, 3, 0]], dtype=float) * 1e-3 * motion_scale
    ang = np.array([[0.1, 0, 0], [0, 0.05, 0.05]], dtype=float) * motion_scale
    motion = SegmentedSinusoidalMotion(lin, ang, 3.0, g.p_world_obj)
    sensor = _default_sensor(noise, velocity) if sensor is None else sensor
    return simulate_grasp(
        hand, obj, g.q, (g.R_world_obj, g.p_world_obj), motion, t_end, dt_sample,
        contact=ContactType.ROLLING_TWIST, substeps=substeps, sensor=sensor, rng=seed, contacts0=g.s, progress=progress,
    )
