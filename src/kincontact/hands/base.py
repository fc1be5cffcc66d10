"""Hands: fingertip poses and twists from joint angles and velocities.

A :class:`Hand` maps joint angles ``q (..., nq)`` (and velocities ``qd``) to the poses and
``LOCAL_WORLD_ALIGNED`` twists of its fingertip frames (``docs/conventions.md``). Backends (the built-in
serial-chain description, Pinocchio, MuJoCo) implement :meth:`Hand.tip_poses` and
:meth:`Hand.tip_jacobians`, and those that compute both in one pass override :meth:`Hand.kinematics`;
the rest is shared here. :meth:`Hand.kinematics_with_derivatives` adds the change of the tip twists with the
joint angles that the angle-noise term of :meth:`Hand.fingertip_log` needs (central differences here;
Pinocchio's adapter overrides it with its analytic derivatives).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .._validate import JOINT_LIMIT_MARGIN, as_array, implausible
from ..errors import InputError
from ..logs import FingertipLog, JointLog
from ..surfaces import Surface

__all__ = ["Hand"]

_FD_STEP = 1e-6  # central-difference step (rad, m) of the default twist derivative
_FD_BATCH = 1024  # up to this many displaced configurations go to the backend in one call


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

    def kinematics_with_derivatives(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`kinematics` for ``q (..., nq)`` and, for velocities ``qd`` of the same shape, ``K (..., n, 6, nq)``:
        how an error ``δq`` in the joint angles changes the ``LOCAL_WORLD_ALIGNED`` tip twist ``V = J(q) qd``
        that an object moving rigidly with the tip shows at the tip's computed origin, ``δV = K δq`` (first order).

        Column ``k`` is ``∂(J qd)/∂q_k`` at fixed ``qd`` minus ``ω × ∂p/∂q_k`` in the linear rows: the tip
        really is ``J_v δq`` away from where it is computed, and a point of the rotating object there moves
        by ``ω × J_v δq`` less than at the true tip. (This is what Pinocchio's ``getFrameVelocityDerivatives``
        returns for ``LOCAL_WORLD_ALIGNED``.) Units: ``K`` in (m/s, rad/s) per rad (or per m, prismatic).

        The default takes ``∂J/∂q`` by central differences (step 1e-6) through :meth:`tip_jacobians`,
        2·nq extra Jacobians per sample; backends with analytic derivatives override it.
        """
        q = self.check_q(q)
        qd = self.check_q(qd, "qd")
        if qd.shape != q.shape:
            raise InputError(f"qd: expected the shape of q {q.shape}, got {qd.shape}")
        lead, nq, n, h = q.shape[:-1], self.nq, self.n, _FD_STEP
        q, qd = q.reshape(-1, nq), qd.reshape(-1, nq)
        R, p, J = self.kinematics(q)
        E = np.eye(nq) * h
        K = np.empty(J.shape)
        if len(q) * 2 * nq <= _FD_BATCH:  # few samples (a tracker's one): one call for all displaced configurations
            Jpm = self.tip_jacobians(np.concatenate([q[None] + E[:, None], q[None] - E[:, None]]))  # (2nq, m, n, 6, nq)
            dJ = (Jpm[:nq] - Jpm[nq:]) / (2 * h)
            K[:] = np.moveaxis(np.einsum("kmfij,mj->kmfi", dJ, qd), 0, -1)
        else:  # many samples: one displaced joint at a time (memory)
            for k in range(nq):
                dJ = (self.tip_jacobians(q + E[k]) - self.tip_jacobians(q - E[k])) / (2 * h)
                K[..., k] = np.einsum("mfij,mj->mfi", dJ, qd)
        w = np.einsum("mfij,mj->mfi", J[..., 3:, :], qd)
        K[..., :3, :] -= np.cross(w[..., :, None], J[..., :3, :], axis=-2)
        return R.reshape(lead + (n, 3, 3)), p.reshape(lead + (n, 3)), J.reshape(lead + (n, 6, nq)), K.reshape(lead + (n, 6, nq))

    def compiled_kinematics(self):
        """The compiled form of this hand's kinematics (:class:`kincontact.hands.compiled.CompiledKinematics`: poses,
        Jacobians, twist derivatives and a tracker's per-sample twists and covariance in one numba call), made
        once per hand and checked equal to this backend's kinematics; None when the backend's model is not one it
        reads or has joints it does not handle (then this backend is the only path)."""
        from .compiled import compiled_kinematics

        return compiled_kinematics(self)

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
        with the tip (first order, :meth:`kinematics_with_derivatives`: analytic where the backend has them,
        else central differences).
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
        # the compiled tree kinematics where the hand has them (one numba call for the log; equal to this
        # backend's to round-off, as the tracker uses them), unless KINCONTACT_KERNELS=numpy selects the reference
        from ..kernels import backend

        ck = self.compiled_kinematics() if backend() == "numba" else None
        if ck is not None:
            R, p, J, K = ck.kinematics_with_derivatives(q, qd)
            K = K if q_cov is not None else None
        elif q_cov is not None:
            R, p, J, K = self.kinematics_with_derivatives(q, qd)
        else:
            R, p, J = self.kinematics(q)
            K = None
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
            # J C Jᵀ as batched products (a three-operand einsum loops over every index: 25x slower at 1 kHz)
            cov = (J @ C) @ np.swapaxes(J, -1, -2)
        if q_cov is not None and K is not None:
            Cq = as_cov(q_cov, "q_cov")
            cq = (K @ Cq) @ np.swapaxes(K, -1, -2)
            cov = cq if cov is None else cov + cq
        return FingertipLog(log.t, p, R, V[..., :3], V[..., 3:], self.finger_names, cov, dict(log.truth))
