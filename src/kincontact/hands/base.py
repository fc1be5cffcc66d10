"""Hands: fingertip poses and twists from joint angles and velocities.

A :class:`Hand` maps joint angles ``q (..., nq)`` (and velocities ``qd``) to the poses and
``LOCAL_WORLD_ALIGNED`` twists of its fingertip frames (``docs/conventions.md``). Backends (the built-in
serial-chain description, Pinocchio, MuJoCo) implement :meth:`Hand.tip_poses` and
:meth:`Hand.tip_jacobians`, and those that compute both in one pass override :meth:`Hand.kinematics`;
the rest is shared here.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .._validate import JOINT_LIMIT_MARGIN, as_array, implausible
from ..errors import InputError
from ..logs import FingertipLog, JointLog
from ..surfaces import Surface

__all__ = ["Hand"]


class Hand(ABC):
    """A multi-fingered hand: named joints, named fingertip frames, and a fingertip surface per finger.

    Attributes
    ----------
    joint_names : tuple of str, the ``nq`` joints that a joint log measures (independent joints; coupled
        joints are driven from them inside the backend).
    finger_names : tuple of str, the ``n`` fingertip frame names.
    surfaces : tuple of :class:`~kincontact.surfaces.Surface`, one per fingertip, in tip coordinates.
    lower, upper : optional arrays ``(nq,)`` of joint limits (rad, or m), set by backends whose model
        states them; :meth:`fingertip_log` then refuses angles far outside them (likely degrees).
    """

    joint_names: tuple[str, ...]
    finger_names: tuple[str, ...]
    surfaces: tuple[Surface, ...]

    @abstractmethod
    def tip_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip poses for joint angles ``q (..., nq)``: ``R_world_tip (..., n, 3, 3)``, ``p_world_tip (..., n, 3)`` (m)."""

    @abstractmethod
    def tip_jacobians(self, q: np.ndarray) -> np.ndarray:
        """Fingertip Jacobians ``(..., n, 6, nq)``: ``LOCAL_WORLD_ALIGNED`` tip twist (v, ω) = J @ qd."""

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tip poses and Jacobians together: ``R_world_tip (..., n, 3, 3)``, ``p_world_tip (..., n, 3)`` (m) and
        the ``LOCAL_WORLD_ALIGNED`` Jacobians ``(..., n, 6, nq)``. Backends that compute them in one pass
        override this; the default calls :meth:`tip_poses` and :meth:`tip_jacobians`."""
        R, p = self.tip_poses(q)
        return R, p, self.tip_jacobians(q)

    @property
    def n(self) -> int:
        """Number of fingers."""
        return len(self.finger_names)

    @property
    def nq(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    def check_q(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a float array whose last axis has one entry per joint (``nq``); InputError otherwise."""
        q = as_array(q, name)
        if q.shape[-1:] != (self.nq,):
            raise InputError(f"{name}: expected last axis of length {self.nq} (joints {list(self.joint_names)}), got shape {q.shape}")
        return q

    def _check_limits(self, q: np.ndarray) -> None:
        """Plausibility: joint angles ``q (m, nq)`` within the model's limits (if known) ± JOINT_LIMIT_MARGIN."""
        lo, hi = getattr(self, "lower", None), getattr(self, "upper", None)
        if lo is None or hi is None:
            return
        lo = np.broadcast_to(np.asarray(lo, dtype=float), (self.nq,))
        hi = np.broadcast_to(np.asarray(hi, dtype=float), (self.nq,))
        over = np.maximum(lo - JOINT_LIMIT_MARGIN - q, q - hi - JOINT_LIMIT_MARGIN)  # > 0: too far out
        over = np.where(np.isfinite(over), over, -np.inf)
        if np.any(over > 0):
            i, j = np.unravel_index(int(np.argmax(over)), over.shape)
            deg = q[:, j] * np.pi / 180.0
            hint = " (looks like degrees)" if np.all((deg >= lo[j] - JOINT_LIMIT_MARGIN) & (deg <= hi[j] + JOINT_LIMIT_MARGIN)) else ""
            implausible(
                f"joint log: joint {self.joint_names[j]!r} at {q[i, j]:.4g} rad (sample {i}) is more than {JOINT_LIMIT_MARGIN:g} rad "
                f"outside the model's limits [{lo[j]:.3g}, {hi[j]:.3g}] rad{hint}"
            )

    def tip_twists(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Fingertip twists ``(..., n, 6)``, ``LOCAL_WORLD_ALIGNED``, (v, ω), for ``q, qd (..., nq)``."""
        q = self.check_q(q)
        qd = self.check_q(qd, "qd")
        return np.einsum("...fij,...j->...fi", self.tip_jacobians(q), qd)

    def fingertip_log(
        self, log: JointLog, joint_cov: np.ndarray | float | None = None, q_cov: np.ndarray | float | None = None
    ) -> FingertipLog:
        """The fingertip-level log of a joint log (joints matched by name; ``log.qd`` required).

        ``joint_cov``: covariance of the joint *velocities* ``(nq, nq)``, variances ``(nq,)`` or one variance;
        ``q_cov``: the same for the joint *angles*. Both are propagated into ``twist_cov``
        (``LOCAL_WORLD_ALIGNED``): velocity noise through the Jacobian, angle noise through the change of
        the Jacobian with ``q`` and through the tip position error it causes, seen by an object rotating
        with the tip (first order, derivatives by central differences).
        """
        idx = []
        for name in self.joint_names:
            if name not in log.joint_names:
                raise InputError(f"joint log: joint {name!r} of the hand is missing (log has {list(log.joint_names)})")
            idx.append(log.joint_names.index(name))
        if log.qd is None:
            raise InputError("joint log: no joint velocities (qd); derive them first (kincontact.signals.joint_velocities)")
        q = log.q[:, idx]
        self._check_limits(q)
        qd = log.qd[:, idx]
        R, p, J = self.kinematics(q)
        V = np.einsum("mfij,mj->mfi", J, qd)
        cov = None

        def as_cov(C, what):
            C = np.asarray(C, dtype=float)
            C = np.full(self.nq, float(C)) if C.ndim == 0 else C
            C = np.diag(C) if C.ndim == 1 else C
            if C.shape != (self.nq, self.nq) or not np.all(np.isfinite(C)):
                raise InputError(f"{what}: expected ({self.nq},) variances or a ({self.nq}, {self.nq}) covariance, got shape {C.shape}")
            return C

        if joint_cov is not None:
            C = as_cov(joint_cov, "joint_cov")
            cov = np.einsum("mfij,jk,mflk->mfil", J, C, J)
        if q_cov is not None:
            Cq = as_cov(q_cov, "q_cov")
            h = 1e-6
            K = np.empty(J.shape)  # (m, n, 6, nq): d(twist)/dq at fixed qd, plus the tip-position effect
            for k in range(self.nq):
                dq = np.zeros(self.nq)
                dq[k] = h
                dJ = (self.tip_jacobians(q + dq) - self.tip_jacobians(q - dq)) / (2 * h)
                K[..., k] = np.einsum("mfij,mj->mfi", dJ, qd)
            w = V[..., 3:]
            K[..., :3, :] -= np.cross(w[..., :, None], J[..., :3, :], axis=-2)
            cq = np.einsum("mfij,jk,mflk->mfil", K, Cq, K)
            cov = cq if cov is None else cov + cq
        return FingertipLog(log.t, p, R, V[..., :3], V[..., 3:], self.finger_names, cov, dict(log.truth))
