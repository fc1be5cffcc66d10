"""Two-way cross-check of a tracking run: a second acquisition from the log's other end, and uncertainty
that the two runs' disagreement calibrates.

A tracking estimator reports the uncertainty its own model implies. Where the model is wrong (an object
whose curvature differs between directions, noise that is not white, a cold start caught in a wrong
minimum) that uncertainty is too small, and nothing in one run can tell. A second run on the same log
played backwards (:func:`reversed_log`: time reversed, twists negated; the contact kinematics are
reversible) starts from the other end with its own cold start, so its errors come from a different
acquisition and a different history. Where both runs see the finger in contact, sample by sample:

* the difference ``d = p_f - p_b`` of the two contact points (tip coordinates) is tested against the sum
  of the two covariances (the squared Mahalanobis distance ``D²`` on the tangent plane, rank 2);
* **calibration**: if both covariances were honest, ``D²`` would be χ²(2)-distributed: the two runs'
  estimates at a sample rest on the data before it and after it, nearly disjoint (the cold starts'
  look-ahead and shared model biases aside, which make ``D²`` smaller, never larger); the running median of ``D²`` over
  ``calibration_span`` seconds divided by the χ²(2) median scales the reported covariance up where it is
  larger (never down);
* **disagreement**: where ``D²`` over that factor exceeds the χ²(2) quantile ``level`` the other run's point
  lies outside what even the calibrated covariance allows: its tangential offset is added to the covariance (``+ d dᵀ``), so the
  other answer lies at one standard deviation — the data do not decide between them, and the result says so.

The point estimate stays the forward run's (causal apart from its cold start's look-ahead): choosing the
run with the lower inconsistency was tried and is not reliable under noise (on a box edge with 1e-3 rad it
picked the wrong run for 28 % of the samples). Presence flags stay the forward run's. Fresh noise added
to the backward run's twists (``reversed_log(log, rng)``) changed coverage by a few percent either way on
the tuning seeds and is not used. What the cross-check cannot see is an error both runs share: a bias of
the model under noise, the same wrong minimum from both ends. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ._linalg import chi2_ppf, tangent_mahalanobis2
from ._validate import check_instance, check_options
from .errors import InputError
from .logs import FingertipLog
from .scene import Scene
from .signals import running_median

__all__ = ["CrossCheckOptions", "reversed_log", "reversed_result", "cross_check"]

@dataclass(frozen=True)
class CrossCheckOptions:
    """Settings of :func:`cross_check`."""

    level: float = 0.99
    """χ²(2) quantile above which the two runs' contact points disagree."""
    calibration_span: float = 1.0
    """Seconds over which the running median of the squared Mahalanobis distance calibrates the covariance."""

    def __post_init__(self):
        check_options(self)
        if not 0.5 <= self.level < 1.0:
            raise InputError(f"CrossCheckOptions.level: expected a probability in [0.5, 1), got {self.level}")
        if not (np.isfinite(self.calibration_span) and self.calibration_span > 0):
            raise InputError(f"CrossCheckOptions.calibration_span: expected a positive number of seconds, got {self.calibration_span}")


def reversed_log(log: FingertipLog, rng: np.random.Generator | None = None) -> FingertipLog:
    """The log played backwards: sample ``k`` of the result is sample ``m-1-k`` of ``log`` at time
    ``t[0] + t[-1] - t[m-1-k]``, with the tip twists negated (poses and covariances unchanged).

    ``rng``: also add fresh noise drawn from the log's ``twist_cov`` to the twists, so that a run on the
    result differs from one on ``log`` by a new noise realisation as well (none without a covariance)."""
    check_instance(log, FingertipLog, "log")
    if rng is not None:
        check_instance(rng, np.random.Generator, "rng")
    cov = log.twist_cov
    lin, ang = -log.tip_lin_vel[::-1], -log.tip_ang_vel[::-1]
    if cov is not None:
        cov = np.broadcast_to(cov, (log.m, log.n, 6, 6))[::-1].copy()
        if rng is not None:
            w, V = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
            z = np.einsum("mfij,mfj->mfi", V * np.sqrt(np.maximum(w, 0.0))[..., None, :], rng.standard_normal((log.m, log.n, 6)))
            lin, ang = lin + z[..., :3], ang + z[..., 3:]
    return FingertipLog(
        t=log.t[0] + log.t[-1] - log.t[::-1],
        tip_pos=log.tip_pos[::-1].copy(),
        tip_rot=log.tip_rot[::-1].copy(),
        tip_lin_vel=lin,
        tip_ang_vel=ang,
        finger_names=log.finger_names,
        twist_cov=cov,
    )


#: what :func:`cross_check` reads of a result
_NEEDED = ("finger_names", "t", "contact_point_tip", "point_cov_tip", "in_contact", "cycle_time", "init")
#: result fields that are velocities: negated when time runs backwards
_VELOCITIES = ("object_lin_vel", "object_ang_vel")


def reversed_result(res: Any, t: np.ndarray) -> Any:
    """A result of a run on :func:`reversed_log` put back in the original time order: every per-sample
    array (first axis ``m``) reversed, object velocities negated, ``t`` the original time stamps.
    Per-sample arrays in ``res.init`` are reversed too."""
    if not _is_result(res):
        raise InputError(f"reversed_result: expected an estimator result (kincontact.ObserverResult), got {type(res).__name__}")
    t = np.asarray(t, dtype=float)
    m = len(t)
    if t.ndim != 1 or m != len(res.t):
        raise InputError(f"reversed_result: t must have the result's {len(res.t)} samples, got shape {t.shape}")
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        if f.name == "t":
            changes["t"] = t.copy()
        elif isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == m:
            changes[f.name] = -v[::-1] if f.name in _VELOCITIES else v[::-1].copy()
    if hasattr(res, "init"):
        per_sample = lambda v: isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == m  # noqa: E731
        changes["init"] = _map_info(res.init, lambda v: v[::-1].copy() if per_sample(v) else v)
    return dataclasses.replace(res, **changes)


def _is_result(r: Any) -> bool:
    """Whether ``r`` is a result of the estimators' layout (a dataclass instance with the fields read here)."""
    return dataclasses.is_dataclass(r) and not isinstance(r, type) and all(hasattr(r, a) for a in _NEEDED)


def _map_info(info: Any, f: Callable[[Any], Any]) -> Any:
    """A copy of a result's ``init`` (:class:`kincontact.result.InitInfo` or a dict) with ``f`` applied to
    every value (the ``extra`` entries too)."""
    if isinstance(info, dict):
        return {k: f(v) for k, v in info.items()}
    if dataclasses.is_dataclass(info) and not isinstance(info, type):
        ch = {fl.name: f(getattr(info, fl.name)) for fl in dataclasses.fields(info) if fl.name != "extra"}
        if hasattr(info, "extra"):
            ch["extra"] = {k: f(v) for k, v in info.extra.items()}  # pyright: ignore[reportAttributeAccessIssue]  # checked
        return dataclasses.replace(info, **ch)
    return info


def cross_check(fwd: Any, bwd: Any, scene: Scene, options: CrossCheckOptions | None = None) -> Any:
    """The forward result ``fwd`` with its point covariances calibrated and widened by the backward result
    ``bwd`` (already in forward time order, :func:`reversed_result`); module docstring.

    Both results have the layout of :class:`kincontact.result.ObserverResult` on the same time stamps and
    fingers. Returns a copy of ``fwd`` with ``point_cov_tip`` replaced and in ``init["cross_check"]``:
    ``scale (m, n)`` (the covariance factor applied, ≥ 1), ``disagree (m, n)`` (bool: the other run's point
    lies outside the ``level`` region), ``d2 (m, n)`` (NaN where a run reports the finger out of contact),
    ``backward`` (how the backward run started) and summary figures.
    """
    opt = CrossCheckOptions() if options is None else check_instance(options, CrossCheckOptions, "options")
    check_instance(scene, Scene, "scene")
    for what, r in (("fwd", fwd), ("bwd", bwd)):
        if not _is_result(r):
            raise InputError(f"cross_check: {what} must be an estimator result (kincontact.ObserverResult), got {type(r).__name__}")
    if len(scene.surfaces) != len(fwd.finger_names):
        raise InputError(f"cross_check: the scene has {len(scene.surfaces)} fingers, the results {len(fwd.finger_names)}")
    if tuple(fwd.finger_names) != tuple(bwd.finger_names) or fwd.t.shape != bwd.t.shape or not np.allclose(fwd.t, bwd.t):
        raise InputError("cross_check: the two results must cover the same samples and fingers")
    m, n = fwd.in_contact.shape
    pf, pb = np.asarray(fwd.contact_point_tip), np.asarray(bwd.contact_point_tip)
    Cf, Cb = np.asarray(fwd.point_cov_tip), np.asarray(bwd.point_cov_tip)
    both = np.asarray(fwd.in_contact, bool) & np.asarray(bwd.in_contact, bool)
    both &= np.all(np.isfinite(pf), -1) & np.all(np.isfinite(pb), -1)
    # tangent-plane projector at the forward point (the covariances are rank 2 there)
    nrm = np.stack([scene.surfaces[i].normal(pf[:, i]) for i in range(n)], axis=1)
    Pt = np.eye(3) - nrm[..., :, None] * nrm[..., None, :]
    d = np.einsum("mfij,mfj->mfi", Pt, pb - pf)
    S = Cf + Cb
    d2 = np.where(both, tangent_mahalanobis2(np.where(np.isfinite(S), S, 0.0), d), np.nan)
    dt = float(np.median(np.diff(fwd.t))) if m > 1 else 1.0
    k = int(round(opt.calibration_span / dt))
    scale = np.ones((m, n))
    ref = chi2_ppf(0.5, 2)  # the median of χ²(2), 2 ln 2
    for i in range(n):
        med = running_median(np.minimum(d2[:, i], 1e12), k) / ref
        # samples of one run only: the finger's factor over the whole log (1 when it has none)
        whole = np.nanmedian(d2[:, i]) / ref if both[:, i].any() else 1.0
        scale[:, i] = np.maximum(1.0, np.where(np.isfinite(med), med, whole))
    # a disagreement is what the calibrated covariances do not explain
    disagree = both & (np.nan_to_num(d2, nan=0.0) / scale > chi2_ppf(opt.level, 2))
    cov = Cf * scale[..., None, None] + np.where(disagree[..., None, None], d[..., :, None] * d[..., None, :], 0.0)
    inc = np.asarray(fwd.in_contact, bool)
    report = {
        "scale": scale,
        "disagree": disagree,
        "d2": d2,
        "backward": bwd.init.get("how"),
        "median_scale": [float(np.median(scale[inc[:, i], i])) if inc[:, i].any() else 1.0 for i in range(n)],
        "disagree_fraction": [float(disagree[inc[:, i], i].mean()) if inc[:, i].any() else 0.0 for i in range(n)],
    }
    init = _map_info(fwd.init, lambda v: v)
    init["cross_check"] = report
    return dataclasses.replace(fwd, point_cov_tip=cov, cycle_time=np.asarray(fwd.cycle_time) + np.asarray(bwd.cycle_time), init=init)

