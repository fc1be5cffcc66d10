"""Measurement noise of a joint log, estimated from the log itself.

A real log rarely states its noise. White noise of standard deviation ``σ`` on samples ``x_j`` shows in
their ``k``-th differences ``Δᵏx_j = Σ_i (−1)^i C(k, i) x_{j+i}``: the noise part has variance
``C(2k, k) σ²`` while a smooth signal's part shrinks like ``(ω Δt)ᵏ``. The estimate is the robust
(median absolute deviation) standard deviation of ``Δᵏx`` over ``√C(2k, k)``, the smallest over
``k = 2, 3, 4`` (the one least polluted by the signal). A signal that changes fast compared with the
sampling still leaks in, so at low rates the estimate errs high: the estimators' residual-based scale
(:mod:`kincontact.window`, :mod:`kincontact.observer`) only ever inflates the covariance built from it.

Joint velocities the tool derives from the angles by central differences have the noise
``σ_q / (√2 Δt)`` (:func:`kincontact.signals.velocity_noise_std`); measured velocities that are in fact central
differences of the logged angles (a common driver habit) are recognised as such and treated alike;
other measured velocities get their own estimate. Units: rad, rad/s (m, m/s for prismatic joints).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np

from .errors import InputError

__all__ = ["JointNoise", "hf_noise_std", "estimate_joint_noise", "Q_STD_FLOOR", "QD_REL_FLOOR"]

Q_STD_FLOOR = 1e-5
"""Lower bound of an estimated joint-angle noise (rad): a fine encoder's resolution; keeps covariances regular."""
QD_REL_FLOOR = 1e-3
"""Lower bound of an estimated joint-velocity noise, relative to the joint's RMS velocity."""
_MAD = 1.4826  # MAD → standard deviation for Gaussian samples


def hf_noise_std(x: np.ndarray, orders=(2, 3, 4)) -> np.ndarray:
    """White-noise standard deviation per column of uniformly sampled ``x (m,)`` or ``(m, k)`` from its
    high-frequency content (module docstring). Columns with fewer than 8 samples give NaN."""
    x = np.asarray(x, dtype=float)
    flat = x.reshape(x.shape[0], -1)
    m = flat.shape[0]
    best = np.full(flat.shape[1], np.inf)
    for k in orders:
        if m < k + 8:
            continue
        d = np.diff(flat, n=k, axis=0)
        mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
        best = np.minimum(best, _MAD * mad / np.sqrt(comb(2 * k, k)))
    best[~np.isfinite(best)] = np.nan
    return best.reshape(x.shape[1:])


@dataclass(frozen=True)
class JointNoise:
    """The noise model of a joint log: per-joint standard deviations and where they come from."""

    q_std: np.ndarray
    """Joint-angle noise (rad), ``(nq,)``."""
    qd_std: np.ndarray
    """Joint-velocity noise (rad/s), ``(nq,)``."""
    q_source: str
    """``"given"`` (a hint) or ``"estimated"``."""
    qd_source: str
    """``"given"``, ``"estimated"`` (from the velocities' own content), ``"derived"`` (central differences of
    the angles, by the tool or recognised in the log) or ``"filtered"`` (low-passed derivative)."""

    @property
    def q_var(self) -> np.ndarray:
        return self.q_std**2

    @property
    def qd_var(self) -> np.ndarray:
        return self.qd_std**2

    def describe(self) -> dict:
        """A dict for results (median over joints and the sources)."""
        return {
            "q_std_median": float(np.median(self.q_std)),
            "qd_std_median": float(np.median(self.qd_std)),
            "q_source": self.q_source,
            "qd_source": self.qd_source,
        }


def estimate_joint_noise(
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    *,
    derived: bool,
    cutoff: float | None = None,
    joint_noise: float | None = None,
    velocity_noise: float | None = None,
) -> JointNoise:
    """Noise of joint angles ``q (m, nq)`` and velocities ``qd (m, nq)`` at stamps ``t (m,)`` s.

    ``derived``: ``qd`` was computed by the tool from ``q`` (central differences, or the low-pass
    derivative with ``cutoff`` Hz); ``joint_noise`` / ``velocity_noise``: hints (rad, rad/s) that replace
    the estimates. Estimates are floored at :data:`Q_STD_FLOOR` and :data:`QD_REL_FLOOR` × RMS velocity.
    """
    from .signals import velocity_noise_std

    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if q.ndim != 2 or qd.shape != q.shape or t.shape != q.shape[:1]:
        raise InputError(f"estimate_joint_noise: expected t (m,), q and qd (m, nq); got {t.shape}, {q.shape}, {qd.shape}")
    m, nq = q.shape
    dt = float(np.median(np.diff(t))) if m > 1 else 1.0
    if joint_noise is not None:
        q_std, q_src = np.full(nq, float(joint_noise)), "given"
    else:
        est = hf_noise_std(q)
        q_std, q_src = np.maximum(np.nan_to_num(est, nan=Q_STD_FLOOR), Q_STD_FLOOR), "estimated"
    rms = np.sqrt(np.mean(qd**2, axis=0)) if m else np.zeros(nq)
    if velocity_noise is not None:
        qd_std, qd_src = np.full(nq, float(velocity_noise)), "given"
    elif derived:
        if cutoff is None:
            qd_std, qd_src = q_std / (np.sqrt(2.0) * dt), "derived"
        else:
            qd_std, qd_src = np.array([velocity_noise_std(t, s, cutoff) for s in q_std]), "filtered"
    else:
        own = np.nan_to_num(hf_noise_std(qd), nan=0.0)
        # velocities that are central differences of the logged angles: their difference has no noise of its own
        diff = np.nan_to_num(hf_noise_std(qd - np.gradient(q, t, axis=0)), nan=np.inf) if m >= 3 else np.full(nq, np.inf)
        from_q = q_std / (np.sqrt(2.0) * dt)
        recognised = diff < 0.1 * np.maximum(own, 1e-300)
        qd_std = np.where(recognised, from_q, own)
        qd_src = "derived" if recognised.all() else "estimated"
    qd_std = np.maximum(qd_std, QD_REL_FLOOR * np.maximum(rms, 1e-12))
    return JointNoise(q_std, qd_std, q_src, qd_src)
