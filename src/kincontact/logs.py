"""In-memory logs: fingertip-level and joint-level measurement series, validated on construction.

Conventions: ``docs/conventions.md``. Arrays are indexed sample first, then finger.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validate import as_array, check_rotations, finger_indices
from .errors import InputError

__all__ = ["FingertipLog", "JointLog"]

#: smallest allowed largest variance of a twist covariance matrix (in the log's units squared): below it
#: the inverse overflows in floating point
MIN_COVARIANCE = 1e-60


def _names(names, n: int, what: str, default_prefix: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{default_prefix}{i}" for i in range(n))
    names = tuple(str(x) for x in np.asarray(names).reshape(-1))
    if len(names) != n:
        raise InputError(f"{what}: expected {n} names, got {len(names)}")
    if len(set(names)) != len(names):
        raise InputError(f"{what}: names must be unique, got {list(names)}")
    if any(not x.strip() for x in names):
        raise InputError(f"{what}: names must not be blank")
    return names


@dataclass(frozen=True)
class FingertipLog:
    """Fingertip poses and twists of ``n`` fingers over ``m`` samples.

    - ``t (m,)`` s, strictly increasing;
    - ``tip_pos (m, n, 3)`` m: tip frame origins in world coordinates (``p_world_tip``);
    - ``tip_rot (m, n, 3, 3)``: rotations world ← tip (``R_world_tip``);
    - ``tip_lin_vel (m, n, 3)`` m/s and ``tip_ang_vel (m, n, 3)`` rad/s: the tip frames' twists,
      ``LOCAL_WORLD_ALIGNED`` (velocity of the tip origin, world axes);
    - ``finger_names (n,)``;
    - ``twist_cov``: optional measurement covariance of the twists, ``LOCAL_WORLD_ALIGNED``, (v, ω)
      order, shape ``(m, n, 6, 6)`` (``(6, 6)`` and ``(n, 6, 6)`` are broadcast); positive semidefinite
      (a finger with fewer than six joints gives a singular one, see :class:`kincontact.measure.Problem`).
    """

    t: np.ndarray
    tip_pos: np.ndarray
    tip_rot: np.ndarray
    tip_lin_vel: np.ndarray
    tip_ang_vel: np.ndarray
    finger_names: tuple[str, ...] = ()
    twist_cov: np.ndarray | None = None
    truth: dict = field(default_factory=dict)

    def __post_init__(self):
        pos = as_array(self.tip_pos, "tip_pos", (None, None, 3))
        m, n = pos.shape[:2]
        if m == 0:
            raise InputError("tip_pos: the log has no samples (m = 0)")
        if n == 0:
            raise InputError("tip_pos: the log has no fingers (n = 0)")
        t = as_array(self.t, "t", (m,))
        if m > 1 and np.any(np.diff(t) <= 0):
            raise InputError("t: time stamps must be strictly increasing")
        rot = as_array(self.tip_rot, "tip_rot", (m, n, 3, 3))
        check_rotations(rot, "tip_rot")
        lv = as_array(self.tip_lin_vel, "tip_lin_vel", (m, n, 3))
        av = as_array(self.tip_ang_vel, "tip_ang_vel", (m, n, 3))
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "tip_pos", pos)
        object.__setattr__(self, "tip_rot", rot)
        object.__setattr__(self, "tip_lin_vel", lv)
        object.__setattr__(self, "tip_ang_vel", av)
        object.__setattr__(self, "finger_names", _names(self.finger_names or None, n, "finger_names", "finger"))
        if self.twist_cov is not None:
            c = as_array(self.twist_cov, "twist_cov")
            if c.shape not in ((6, 6), (n, 6, 6), (m, n, 6, 6)):
                raise InputError(f"twist_cov: expected shape (6, 6), ({n}, 6, 6) or ({m}, {n}, 6, 6), got {c.shape}")
            # a full (m, n, 6, 6) array is kept as given, as the other fields: its broadcast view would be read-only,
            # an argument type the compiled observer cycle is compiled for once more (~150 s of CPU)
            if c.shape != (m, n, 6, 6):
                c = np.broadcast_to(c, (m, n, 6, 6))
            if np.abs(c - np.swapaxes(c, -1, -2)).max() > 1e-9 * max(np.abs(c).max(), 1e-300):
                raise InputError("twist_cov: covariance matrices must be symmetric")
            lam = np.linalg.eigvalsh(c)
            if np.any(lam[..., 0] < -1e-9 * np.maximum(lam[..., -1], 1e-300)) or np.any(lam[..., -1] <= 0):
                raise InputError("twist_cov: covariance matrices must be positive semidefinite and non-zero")
            if np.any(lam[..., -1] < MIN_COVARIANCE):
                raise InputError(
                    f"twist_cov: a largest variance of {lam[..., -1].min():.3g} is below {MIN_COVARIANCE:g}; "
                    "its inverse overflows (for exact data leave twist_cov out)"
                )
            object.__setattr__(self, "twist_cov", np.ascontiguousarray(c))

    @property
    def m(self) -> int:
        """Number of samples."""
        return self.tip_pos.shape[0]

    @property
    def n(self) -> int:
        """Number of fingers."""
        return self.tip_pos.shape[1]

    @property
    def twists(self) -> np.ndarray:
        """Tip twists ``(m, n, 6)``, ``LOCAL_WORLD_ALIGNED``, (v, ω)."""
        return np.concatenate([self.tip_lin_vel, self.tip_ang_vel], axis=-1)

    def _part(self, t, tip_pos, tip_rot, tip_lin_vel, tip_ang_vel, finger_names, twist_cov, truth) -> "FingertipLog":
        """A log of samples or fingers picked from this one's arrays (:meth:`select`, :meth:`slice`): valid since
        this one is, so not checked again (the covariances' eigenvalue check of a 1 kHz log costs more than the
        cold start's fits on its first samples, which slice it many times)."""
        out = object.__new__(FingertipLog)
        for name, v in (("t", t), ("tip_pos", tip_pos), ("tip_rot", tip_rot), ("tip_lin_vel", tip_lin_vel), ("tip_ang_vel", tip_ang_vel)):
            object.__setattr__(out, name, v)
        object.__setattr__(out, "finger_names", finger_names)
        object.__setattr__(out, "twist_cov", None if twist_cov is None else np.ascontiguousarray(twist_cov))
        object.__setattr__(out, "truth", truth)
        return out

    def select(self, fingers) -> "FingertipLog":
        """The log restricted to some fingers (indices or names), in the given order."""
        idx = finger_indices(fingers, self.finger_names)
        part = self._part if idx and len(set(idx)) == len(idx) else FingertipLog  # none or repeated: refused as on construction
        return part(
            self.t,
            self.tip_pos[:, idx],
            self.tip_rot[:, idx],
            self.tip_lin_vel[:, idx],
            self.tip_ang_vel[:, idx],
            tuple(self.finger_names[i] for i in idx),
            None if self.twist_cov is None else self.twist_cov[:, idx],
            dict(self.truth),
        )

    def slice(self, sl: slice) -> "FingertipLog":
        """The log restricted to a range of samples."""
        if not isinstance(sl, slice):
            raise InputError(f"slice: expected a slice of samples, got {type(sl).__name__}")
        # no samples or backwards: refused as on construction
        part = self._part if self.t[sl].size and (sl.step is None or sl.step > 0) else FingertipLog
        return part(
            self.t[sl],
            self.tip_pos[sl],
            self.tip_rot[sl],
            self.tip_lin_vel[sl],
            self.tip_ang_vel[sl],
            self.finger_names,
            None if self.twist_cov is None else self.twist_cov[sl],
            {k: v[sl] if isinstance(v, np.ndarray) and v.shape[:1] == self.t.shape else v for k, v in self.truth.items()},
        )


@dataclass(frozen=True)
class JointLog:
    """Joint angles (and optionally velocities) over ``m`` samples.

    - ``t (m,)`` s, strictly increasing; ``joint_names (nq,)``;
    - ``q (m, nq)`` rad (or m for prismatic joints); ``qd (m, nq)`` rad/s, optional;
    - ``truth``: optional ground-truth arrays (name → array with the sample axis first).
    """

    t: np.ndarray
    joint_names: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray | None = None
    truth: dict = field(default_factory=dict)

    def __post_init__(self):
        q = as_array(self.q, "q", (None, None))
        m, nq = q.shape
        if m == 0:
            raise InputError("q: the log has no samples (m = 0)")
        if nq == 0:
            raise InputError("q: the log has no joints (nq = 0)")
        t = as_array(self.t, "t", (m,))
        if m > 1 and np.any(np.diff(t) <= 0):
            raise InputError("t: time stamps must be strictly increasing")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "joint_names", _names(self.joint_names, nq, "joint_names", "joint"))
        if self.qd is not None:
            object.__setattr__(self, "qd", as_array(self.qd, "qd", (m, nq)))

    @property
    def m(self) -> int:
        """Number of samples."""
        return self.q.shape[0]
