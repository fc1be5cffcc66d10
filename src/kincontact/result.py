"""The estimators' shared result type: per-sample contact estimates over a log and how the run started.

:func:`kincontact.observe`, :func:`kincontact.estimate_window`, :func:`kincontact.estimate_joint_log` and
:meth:`kincontact.Tracker.result` all return an :class:`ObserverResult`; :class:`InitInfo` says how the
run was initialised (cold start, a given guess) and, for the window estimator and the joint-log pipeline,
what else the run used (robust weights, the noise model).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .errors import InputError

__all__ = ["InitInfo", "ObserverResult"]


@dataclass
class InitInfo:
    """How an estimator run was initialised and what it used (fields a run did not set stay ``None``).

    Also readable like the dict it replaces (``info["how"]``, ``info.get("noise")``, ``"robust_weight" in
    info``, ``info["noise"] = ...``) for code written against that layout; unknown keys go to ``extra``.
    """

    how: str = ""
    """What was done: ``"the given u0"``, ``"batch identification over the first ... samples"``, ..."""
    estimator: str | None = None
    """``"observer"`` or ``"moving horizon"`` (None: the observer)."""
    u: np.ndarray | None = None
    """``(n, 2)`` the initial chart parameters (rad)."""
    kappa: float | np.ndarray | None = None
    """The cold start's fitted object curvature (1/m)."""
    window: int | None = None
    """Samples the cold start used (the estimates before it ends are the start, which used them)."""
    determined: np.ndarray | None = None
    """``(n,)`` the fingers whose contact the cold start determined."""
    cost_per_dof: float | None = None
    """The cold start's fit cost per degree of freedom (σ² estimate)."""
    window_samples: int | None = None
    """Samples per window of the moving-horizon estimator."""
    decimation: int | None = None
    """Decimation of the moving-horizon estimator's grid."""
    estimated: np.ndarray | None = None
    """``(m,)`` the samples the moving-horizon estimator fitted (earlier ones hold the initial guess)."""
    robust_weight: np.ndarray | None = None
    """``(m, n)`` the moving-horizon estimator's final robust weights (1 = full weight)."""
    noise: dict | None = None
    """The joint noise model of a joint-log run (:meth:`kincontact.noise.JointNoise.describe`)."""
    extra: dict = field(default_factory=dict)
    """Anything else an estimator reported."""

    def __post_init__(self):
        if not isinstance(self.how, str) or not (self.estimator is None or isinstance(self.estimator, str)):
            raise InputError(f"InitInfo: how and estimator must be text, got {self.how!r}, {self.estimator!r}")
        for name in ("window", "window_samples", "decimation"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer))):
                raise InputError(f"InitInfo.{name}: expected a number of samples, got {v!r}")
        if not isinstance(self.extra, dict) or not (self.noise is None or isinstance(self.noise, dict)):
            raise InputError("InitInfo: noise and extra must be dicts")

    @classmethod
    def from_dict(cls, d: "dict | InitInfo | None") -> "InitInfo":
        """An :class:`InitInfo` from the dict layout (keys that are no field go to ``extra``)."""
        if isinstance(d, InitInfo):
            return d
        info = cls()
        for k, v in (d or {}).items():
            info[k] = v
        return info

    def _names(self) -> tuple[str, ...]:
        return tuple(f.name for f in fields(self) if f.name != "extra")

    def __getitem__(self, key: str) -> Any:
        if key in self._names():
            v = getattr(self, key)
            if v is None:
                raise KeyError(key)
            return v
        return self.extra[key]

    def __setitem__(self, key: str, value: Any) -> None:
        if key in self._names():
            setattr(self, key, value)
        else:
            self.extra[key] = value

    def __contains__(self, key: object) -> bool:
        try:
            self[key]  # pyright: ignore[reportArgumentType]  # any key: False when absent
        except (KeyError, TypeError):
            return False
        return True

    def get(self, key: str, default: Any = None) -> Any:
        """``info[key]`` or ``default`` when it is not set."""
        try:
            return self[key]
        except KeyError:
            return default

    def __bool__(self) -> bool:
        return bool(self.how) or any(getattr(self, k) is not None for k in self._names() if k != "how") or bool(self.extra)


@dataclass(frozen=True)
class ObserverResult:
    """Per-sample estimates over a log (sample first, then finger); see :class:`kincontact.observer.Estimate`.

    ``cycle_time (m,)`` holds the wall-clock seconds of each cycle; ``init`` how the run started.
    """

    finger_names: tuple[str, ...]
    t: np.ndarray
    s: np.ndarray
    u: np.ndarray
    contact_point_tip: np.ndarray
    contact_point_world: np.ndarray
    normal_world: np.ndarray
    point_cov_tip: np.ndarray
    object_lin_vel: np.ndarray
    object_ang_vel: np.ndarray
    consistent: np.ndarray
    in_contact: np.ndarray
    inconsistency: np.ndarray
    iterations: np.ndarray
    curvature: np.ndarray
    chi2: np.ndarray
    cycle_time: np.ndarray
    init: InitInfo = field(default_factory=InitInfo)

    def __post_init__(self):  # a dict (the former layout) is accepted and typed
        if not isinstance(self.init, InitInfo):
            object.__setattr__(self, "init", InitInfo.from_dict(self.init))

    @classmethod
    def from_estimates(cls, finger_names, estimates, cycle_time, init: "InitInfo | dict | None" = None) -> "ObserverResult":
        """Stack a sequence of :class:`kincontact.observer.Estimate` (one per sample) into a result."""
        names = [f.name for f in fields(cls) if f.name not in ("finger_names", "cycle_time", "init")]
        arrays = {k: np.array([getattr(e, k) for e in estimates]) for k in names}
        return cls(tuple(finger_names), cycle_time=np.asarray(cycle_time), init=InitInfo.from_dict(init), **arrays)

    def to_arrays(self) -> dict:
        """The ``RESULT.npz`` layout of ``kincontact observe`` (``docs/formats.md``)."""
        return {
            "finger_names": np.array(self.finger_names),
            "t": self.t,
            "s": self.s,
            "u": self.u,
            "contact_point_tip": self.contact_point_tip,
            "contact_point_world": self.contact_point_world,
            "normal_world": self.normal_world,
            "point_cov_tip": self.point_cov_tip,
            "object_lin_vel": self.object_lin_vel,
            "object_ang_vel": self.object_ang_vel,
            "consistent": self.consistent,
            "in_contact": self.in_contact,
            "inconsistency": self.inconsistency,
            "iterations": self.iterations,
            "curvature": self.curvature,
            "chi2": self.chi2,
            "cycle_time": self.cycle_time,
            **({"robust_weight": self.init.robust_weight} if self.init.robust_weight is not None else {}),
            **({"fit_scale": self.init["fit_scale"]} if "fit_scale" in self.init else {}),
            **({k: self.init[k] for k in ("hindsight_scale", "hindsight_disagree", "undetermined", "impossible") if k in self.init}),
            **self._cross_check_arrays(),
        }

    def _cross_check_arrays(self) -> dict:
        cc = self.init.get("cross_check")
        if not cc:
            return {}
        return {"cross_check_scale": cc["scale"], "cross_check_disagree": cc["disagree"]}

    def summary(self) -> str:
        """A readable summary: the method, per finger the share of samples in contact and consistent, the
        final contact (chart parameters) and its standard deviation, the share of its in-contact samples
        reported undetermined (where the estimator marks them), and how the run was initialised."""
        m = len(self.t)
        method = self.init.estimator or "observer"
        und = self.init.get("undetermined")
        lines = [
            f"{method}: {m} samples over {self.t[-1] - self.t[0]:.3f} s, median time per sample {np.median(self.cycle_time) * 1e6:.0f} µs",
            f"{'finger':>16} {'in contact':>10} {'consistent':>10} {'final lon[deg]':>14} {'final colat[deg]':>16} {'std[mm]':>8}"
            + ("" if und is None else f" {'undetermined':>13}"),
        ]
        for i, name in enumerate(self.finger_names):
            std = np.sqrt(max(np.trace(self.point_cov_tip[-1, i]), 0)) * 1e3
            lines.append(
                f"{name:>16} {100 * self.in_contact[:, i].mean():9.1f}% {100 * self.consistent[:, i].mean():9.1f}% "
                f"{np.rad2deg(self.u[-1, i, 0]):14.2f} {np.rad2deg(self.u[-1, i, 1]):16.2f} {std:8.3f}"
                + ("" if und is None else f" {100 * np.mean(und[:, i]) / max(np.mean(self.in_contact[:, i]), 1e-12):12.1f}%")
            )
        if self.init:
            lines.append(f"initialised by {self.init.how or '?'}")
        cc = self.init.get("cross_check")
        if cc:
            lines.append(
                "cross-checked by a run on the log played backwards: covariance scaled by "
                + ", ".join(f"{x:.2g}" for x in cc["median_scale"])
                + " (median per finger); runs disagree in "
                + ", ".join(f"{100 * x:.0f}%" for x in cc["disagree_fraction"])
                + " of the in-contact samples"
            )
        noise = self.init.noise
        if noise:
            lines.append(
                f"noise: joint angles {noise['q_std_median']:.2g} rad ({noise['q_source']}), "
                f"joint velocities {noise['qd_std_median']:.2g} rad/s ({noise['qd_source']}); median over joints"
            )
        return "\n".join(lines)
