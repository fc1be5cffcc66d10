"""Moving-horizon contact estimator: fit the contact trajectory of a time window to all its samples.

The per-sample inconsistency of :mod:`kincontact.measure` pins a rolling contact only across the
instantaneous axis of relative rotation: along that axis (almost tangent to the tip under nearly pure
rolling) one sample says little, and a sub-millimetre model error (a soft contact's depth) moves a
one-sample answer by millimetres. The information is in the *sequence* of axes, tied together by the
contact kinematics. This estimator therefore fits, for a window of the last ``window`` seconds:

* **unknowns** ``θ``: each contact's location at the window's first sample (two tangent coordinates of
  its ray direction, rad) and the object curvature at the contacts (one value shared by all contacts, or
  one per contact, 1/m; optional);
* **trajectory**: from ``θ`` the contacts are carried through the window by Montana's contact equations
  (:func:`kincontact.contact.rolling_rates`, the observer's dynamic step), driven at every sample by the
  relative twist that the sample's object-twist fit gives for the current contacts;
* **cost**: the sum over the window of each sample's whitened inconsistency (object twist and contact
  velocities eliminated, as in :func:`kincontact.measure.evaluate`) plus the *arrival cost* of ``θ``: what
  the samples before the window said, carried forward by the kinematics with process noise (a Gaussian
  from the previous window's Gauss–Newton information of the samples that left the window).

Levenberg–Marquardt on ``θ`` with a Jacobian from a batched forward-difference rollout (all perturbed
copies advance through the window together, so one rollout costs one pass over the window). The window
slides by ``stride`` samples; each fit warm-starts from the previous trajectory.

The output is causal: the estimate at sample ``j`` uses samples up to ``j`` only (the last fit's end
state, carried on through the samples since by the same kinematics). The fits use every k-th sample
(``fit_rate``); the causal estimates are produced at the log's full rate.

Conventions: ``docs/conventions.md`` (twists ``LOCAL_WORLD_ALIGNED``, SI units).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from ._linalg import EYE3, cross, normalize
from ._validate import check_instance, check_log_and_scene, check_options
from .contact import ContactType, rolling_rates
from .errors import InputError
from .logs import FingertipLog
from .measure import Problem, evaluate, relative_twists, retract
from .observer import ObserverResult
from .presence import Presence, classify_fingers, subset_cost
from .scene import Scene
from .start import cold_start
from .surfaces import direction_from_params, params_from_direction, tangent_basis

__all__ = ["WindowOptions", "estimate_window", "smooth_twists", "correlation_time"]

ROBUST_MEMORY = 200
"""Number of recent samples whose median cost per degree of freedom scales the robust weights."""


@dataclass(frozen=True)
class WindowOptions:
    """Settings of :func:`estimate_window` (times in s, angles in rad of ray direction, curvature in 1/m)."""

    window: float = 1.5
    """Length of the horizon (s)."""
    stride: int = 5
    """Fit samples between fits."""
    fit_rate: float = 50.0
    """Rate (Hz) of the samples the fits use (every k-th sample of the log, k ≥ 1)."""
    min_samples: int = 10
    """The first fit waits for this many fit samples (earlier estimates are the initial guess)."""
    prior_std: float = np.deg2rad(20.0)
    """Standard deviation of the initial guess's tangent coordinates."""
    process_std: float = 0.02
    """Random-walk process noise of the contacts between windows, rad/√s (model error of the kinematics)."""
    estimate_curvature: bool = True
    """Estimate the object curvature at the contacts (≥ 0); False: the fixed ``object_curvature``."""
    shared_curvature: bool = True
    """One curvature for all contacts (an object of roughly uniform curvature) instead of one per contact."""
    object_curvature: float = 0.0
    """Object curvature (1/m): the prior mean when estimated, the value used otherwise; 0 = plane."""
    curvature_std: float = 40.0
    """Prior standard deviation of the curvature (1/m)."""
    curvature_process_std: float = 2.0
    """Random-walk process noise of the curvature between windows, (1/m)/√s."""
    max_curvature: float = 500.0
    """Upper bound of the curvature (1/m)."""
    measurement_std: float | None = None
    """Scale σ of the whitened residual. None: 1 with a given twist covariance, else estimated online from
    the consistent fingers' residuals at the predictions (as the observer does)."""
    min_relative_std: float = 1e-3
    """Lower bound of an estimated σ relative to the RMS of the whitened twists."""
    noise_memory: float = 50.0
    """Number of samples over which the online noise estimate averages."""
    max_iter: int = 3
    """Most Levenberg–Marquardt iterations per fit."""
    step_tol: float = 1e-5
    """A fit stops after a step below this (rad, or 1/m over the curvature's prior std)."""
    init_window: int = 40
    """Without an initial guess: samples of the batch identification that starts the estimator
    (:func:`kincontact.observer.cold_start`)."""
    check_consistency: bool = True
    """Leave out, sample by sample, fingers that the others' contacts do not explain (see the observer)."""
    false_alarm: float = 1e-4
    """False-alarm probability of the consistency test."""
    min_inconsistency: float = 0.05
    """... and the inconsistency must exceed this fraction of the finger's own whitened twist energy."""
    robust_scale: float | None = 2.0
    """Scale ``c`` of the robust sample weights (with three or more fingers; Geman–McClure,
    ``docs/derivations.md`` §7): a sample counts with the weight ``min(1, (1 + 1/c²)² / (1 + u/c²)²)`` (its
    covariance inflated by the inverse), ``u`` its inconsistency over the typical one: first at the prediction (its cost
    per degree of freedom over the median of recent predictions), then at every fit that contains it (its
    residual averaged over ``robust_span``, over the window's median). A slip burst then pulls the contacts
    little. None: all weights 1."""
    robust_span: float = 0.25
    """Time span (s) over which the re-weighting averages the residuals (0: each sample alone)."""
    presence_span: float = 0.1
    """Time span (s) over which the contact-presence test pools each finger's evidence
    (:mod:`kincontact.presence`); a finger out of contact is left out of the fits (its contact moves on
    with its relative twist, as for any finger left out) and reported with the prior's uncertainty."""

    def __post_init__(self):  # every field checked by its type (kincontact._validate.check_options)
        check_options(
            self,
            nonnegative=(
                "process_std",
                "curvature_process_std",
                "min_relative_std",
                "step_tol",
                "min_inconsistency",
                "robust_span",
                "presence_span",
            ),
            real=("object_curvature",),
            probability=("false_alarm",),
        )


# ---- the per-sample path: one step of the rollout ---------------------------------------------------------
def _step(sc: Scene, pb: Problem, tw: np.ndarray, s: np.ndarray, kappa: np.ndarray, dt: float, sliding: np.ndarray, prev=None):
    """Evaluate one sample at contacts ``s (K, n, 3)`` and advance them by ``dt``.

    Returns ``(evaluation, s_next, cdot)``. ``kappa (K, n)`` object curvature at each contact; ``tw (n, 6)``
    the sample's ``LOCAL_WORLD_ALIGNED`` tip twists; ``pb`` the sample's problem (its mask and weights: how
    the fingers take part in the object twist; every contact moves with its relative twist to that object
    twist, so a finger left out while it slips keeps rolling). With ``prev = (cdot_prev, dt_prev)`` the step is
    the two-step Adams–Bashforth rule (second order: the fits use decimated samples), else an Euler step.
    """
    ev = evaluate(pb, s, jacobian=False)
    if dt <= 0:
        return ev, s, None
    R, p = pb.R[0], pb.r[0] + pb.centroid[0]
    c_tip = ev.c_tip  # (K, n, 3)
    cw = p + np.einsum("fij,kfj->kfi", R, c_tip)
    w_rel, v_rel = relative_twists(ev.V[:, 0], pb.centroid[0], p, tw, cw)
    # in tip axes
    w_rel = np.einsum("fji,kfj->kfi", R, w_rel)
    v_rel = np.einsum("fji,kfj->kfi", R, v_rel) * sliding[:, None]
    nrm = np.empty_like(c_tip)
    S_f = np.empty(c_tip.shape + (3,))
    for i, surf in enumerate(sc.surfaces):
        nrm[:, i] = surf.normal(c_tip[:, i])
        S_f[:, i] = surf.shape_operator(c_tip[:, i])
    Pt = EYE3 - nrm[..., :, None] * nrm[..., None, :]
    cdot, _ = rolling_rates(S_f, kappa[..., None, None] * Pt, nrm, v_rel, w_rel)
    rate = cdot
    if prev is not None and prev[0] is not None:
        b = 0.5 * dt / prev[1]
        rate = (1.0 + b) * cdot - b * prev[0]
    return ev, normalize(c_tip + rate * dt), cdot


@dataclass
class _Rollout:
    residual: np.ndarray  # (K, W, n*6) whitened (not yet divided by σ)
    s: np.ndarray  # (K, W, n, 3)
    V: np.ndarray  # (K, W, 6) object twist, linear part at the sample's centroid
    evs: list  # per step: the Evaluation (all K copies)


class _Data:
    """The log cut into per-sample problems (built once)."""

    def __init__(self, log: FingertipLog, sc: Scene):
        self.sc = sc
        self.pb = Problem.from_log(log, sc)
        self.t = log.t
        self.tw = log.twists
        self.one = [self.pb.subset(slice(j, j + 1)) for j in range(log.m)]
        self.sliding = np.array([ct is ContactType.SLIDING for ct in sc.contact_types], dtype=float)
        self.mask = np.ones((log.m, sc.n))
        self.weight = np.ones((log.m, sc.n))  # robust weights in (0, 1] (covariance inflated by 1/weight)

    def rollout(self, idx: np.ndarray, s0: np.ndarray, kappa: np.ndarray) -> _Rollout:
        """Carry contacts ``s0 (K, n, 3)`` at sample ``idx[0]`` through the samples ``idx`` (increasing);
        ``kappa (K, n)``. Each step uses the sample's own twists over the time to the next index."""
        K = s0.shape[0]
        W = len(idx)
        n = self.sc.n
        res = np.empty((K, W, n * 6))
        S = np.empty((K, W, n, 3))
        V = np.empty((K, W, 6))
        s = s0
        evs = []
        prev = None
        for k, j in enumerate(idx):
            S[:, k] = s
            pb = self.one[j]
            mk, wk = self.mask[j], self.weight[j]
            if not mk.all() or not np.all(wk == 1.0):
                pb = pb.weighted(mask=mk[None], weight=wk[None])
            dt = self.t[idx[k + 1]] - self.t[j] if k + 1 < W else 0.0
            ev, s, cdot = _step(self.sc, pb, self.tw[j], s, kappa, dt, self.sliding, prev)  # pyright: ignore[reportArgumentType]  # dt: a float
            prev = (cdot, dt)
            res[:, k] = ev.residual[:, 0].reshape(K, n * 6)
            V[:, k] = ev.V[:, 0]
            evs.append(ev)
        return _Rollout(res, S, V, evs)


class _Fitter:
    """Parameters ``θ = (δ (2n), κ (n_κ))`` about a reference ``s̄ (n, 3)`` and the arrival prior on them."""

    def __init__(self, data: _Data, opt: WindowOptions, s_ref: np.ndarray, kappa_ref: np.ndarray, Lam: np.ndarray, sigma2: float):
        """``kappa_ref``: the curvature state's reference (size ``n_κ``; empty: the fixed ``opt.object_curvature``)."""
        self.data, self.opt = data, opt
        n = data.sc.n
        self.n = n
        self.nk = kappa_ref.size
        self.s_ref = s_ref
        self.kappa_ref = kappa_ref
        self.Lam = Lam
        self.Lc = np.linalg.cholesky(0.5 * (Lam + Lam.T)).T  # prior residual Lc θ
        self.sigma = np.sqrt(sigma2)
        self.kmap = np.zeros(n, dtype=int) if self.nk == 1 else np.arange(n)
        self.h = np.full(self.D, 1e-6)
        self.h[2 * n :] = 1e-4

    @property
    def D(self) -> int:
        return 2 * self.n + self.nk

    def unpack(self, theta: np.ndarray):
        """``θ (K, D)`` → contacts ``(K, n, 3)`` and curvatures per contact ``(K, n)``."""
        K = theta.shape[0]
        n = self.n
        s = retract(np.broadcast_to(self.s_ref, (K, n, 3)), theta[:, : 2 * n].reshape(K, n, 2))
        if self.nk:
            kap = np.clip(self.kappa_ref + theta[:, 2 * n :], 0.0, self.opt.max_curvature)[:, self.kmap]
        else:
            kap = np.full((K, n), float(self.opt.object_curvature))
        return s, kap

    def residuals(self, theta: np.ndarray, idx: np.ndarray):
        s, kap = self.unpack(theta)
        ro = self.data.rollout(idx, s, kap)
        r = np.concatenate([ro.residual.reshape(theta.shape[0], -1) / self.sigma, theta @ self.Lc.T], axis=1)
        return r, ro

    def perturbed(self, theta: np.ndarray) -> np.ndarray:
        """``θ`` and its ``D`` forward-difference perturbations, ``(D + 1, D)``."""
        return np.concatenate([theta[None], theta[None] + np.diag(self.h)])

    def jacobian(self, theta: np.ndarray, idx: np.ndarray):
        """Residual, forward-difference Jacobian and the rollout (all ``D + 1`` copies) at ``θ``."""
        r, ro = self.residuals(self.perturbed(theta), idx)
        return r[0], (r[1:] - r[0]).T / self.h, ro

    def fit(self, theta0: np.ndarray, idx: np.ndarray):
        """LM from ``θ0``; returns ``(θ, J, rollout at θ (K = 1), iterations, cost)``; ``J`` is the Jacobian
        at the last linearisation point (``θ`` itself unless the last iteration moved)."""
        opt = self.opt
        theta = theta0.copy()
        lambdas = np.array([0.0, 1e-2, 1e-1, 1.0, 10.0])
        r0, J, ro = self.jacobian(theta, idx)
        ro_theta = _take(ro, 0)
        cost = r0 @ r0
        iters = 0
        scale = np.ones(self.D)
        scale[2 * self.n :] = 1.0 / max(opt.curvature_std, 1e-9)
        eye = np.eye(self.D)
        while iters < opt.max_iter:
            H = J.T @ J
            g = J.T @ r0
            dH = np.diag(np.diag(H)) + 1e-12 * np.trace(H) / self.D * eye
            steps = np.array([-np.linalg.solve(H + lam * dH + 1e-14 * np.trace(H) * eye, g) for lam in lambdas])
            TH = theta[None] + steps
            if self.nk:  # keep the curvature inside its bounds
                TH[:, 2 * self.n :] = np.clip(self.kappa_ref + TH[:, 2 * self.n :], 0.0, opt.max_curvature) - self.kappa_ref
            rt, rot = self.residuals(TH, idx)
            ct = np.sum(rt * rt, axis=1)
            k = int(np.argmin(ct))
            if not ct[k] < cost:
                break
            iters += 1
            step = TH[k] - theta
            theta, cost = TH[k], float(ct[k])
            ro_theta = _take(rot, k)
            if np.max(np.abs(step * scale)) < opt.step_tol or iters >= opt.max_iter:
                break
            r0, J, ro = self.jacobian(theta, idx)
            ro_theta = _take(ro, 0)
        return theta, J, ro_theta, iters, cost

    def transport(self, theta: np.ndarray, idx: np.ndarray):
        """State at ``idx[-1]`` carried from ``θ`` at ``idx[0]``: ``(s (n, 3), κ (n_κ), T)`` with ``T (D, D)``
        the derivative of its tangent coordinates (about ``s``) and curvatures w.r.t. ``θ``."""
        n, D = self.n, self.D
        s, kap = self.unpack(self.perturbed(theta))
        if len(idx) > 1:
            s = self.data.rollout(idx, s, kap).s[:, -1]  # the rollout records the state at each index
        E = tangent_basis(s[0])
        dd = np.einsum("fia,kfi->kfa", E, s[1:] - s[0][None]).reshape(D, 2 * n) / self.h[:, None]
        T = np.zeros((D, D))
        T[: 2 * n] = dd.T
        T[2 * n :, 2 * n :] = np.eye(self.nk)
        kap_new = np.clip(self.kappa_ref + theta[2 * n :], 0.0, self.opt.max_curvature)
        return s[0], kap_new, T


def _take(ro: _Rollout, k: int) -> _Rollout:
    return _Rollout(ro.residual[k : k + 1], ro.s[k : k + 1], ro.V[k : k + 1], None)  # pyright: ignore[reportArgumentType]  # no evs kept


def _robust_weight(u, c: float):
    """Robust weight of samples whose inconsistency is ``u`` times the typical one: Geman–McClure
    ``(1 + 1/c²)² / (1 + u/c²)²``, capped at 1 (samples up to the typical inconsistency keep full weight)."""
    return np.minimum(1.0, ((1.0 + 1.0 / (c * c)) / (1.0 + np.maximum(u, 0.0) / (c * c))) ** 2)


def _window_weights(E: np.ndarray, half: int, c: float) -> np.ndarray:
    """Robust weights ``(W,)`` of a window's samples from their full-weight whitened residuals ``E (W, d)``:
    the residual vectors averaged over ``2 half + 1`` neighbouring samples (a slip lasts longer than a
    sample; the noise averages out), their squared norms ``ρ`` over the window's median ``ρ̃`` into
    :func:`_robust_weight`."""
    from scipy.ndimage import uniform_filter1d

    Es = uniform_filter1d(E, size=2 * half + 1, axis=0, mode="nearest") if half > 0 else E
    rho = np.sum(Es * Es, axis=1)
    return _robust_weight(rho / max(float(np.median(rho)), 1e-300), c)


def smooth_twists(log: FingertipLog, k: int) -> FingertipLog:
    """The log with its twists averaged over ``k`` samples centred on each sample (``k`` rounded up to odd),
    their covariance divided by ``k``: the anti-aliasing step before the fits take every ``k``-th sample, so
    that the samples between carry their information into the fit instead of being dropped. (For white
    noise the average's covariance is the given one over ``k``; for velocities differenced from noisy
    angles it is smaller still, which the estimated noise scale takes up.) The estimate at a sample then
    uses the samples up to ``k // 2`` after it."""
    from scipy.ndimage import uniform_filter1d

    if k <= 1 or log.m < 3:
        return log
    size = min(k + (1 - k % 2), log.m - (1 - log.m % 2))
    lv = uniform_filter1d(log.tip_lin_vel, size=size, axis=0, mode="nearest")
    av = uniform_filter1d(log.tip_ang_vel, size=size, axis=0, mode="nearest")
    cov = None if log.twist_cov is None else log.twist_cov / size
    return FingertipLog(log.t, log.tip_pos, log.tip_rot, lv, av, log.finger_names, cov, log.truth)


def correlation_time(E: np.ndarray) -> float:
    """Integrated correlation time (in samples, ≥ 1) of a residual series ``E (W, d)``:
    ``τ = 1 + 2 Σ_l ρ_l`` over the lags ``l ≥ 1`` up to the first non-positive autocorrelation ``ρ_l`` of the
    residual vectors (Geyer's initial positive sequence), at most ``W``. White residuals give 1; a model
    error that persists over ``k`` samples gives about ``k``, and the data's information shrinks by ``τ``."""
    E = np.asarray(E, dtype=float)
    W = E.shape[0]
    # not centred: a residual offset common to the window is model error too, and counts as correlation
    c0 = float(np.sum(E * E))
    if W < 3 or c0 <= 0:
        return 1.0
    tau = 1.0
    for lag in range(1, W // 2):
        rho = float(np.sum(E[lag:] * E[:-lag])) / c0
        if rho <= 0:
            break
        tau += 2.0 * rho
    return float(min(max(tau, 1.0), W))


def _safe_inv(H: np.ndarray) -> np.ndarray:
    lam, Q = np.linalg.eigh(0.5 * (H + H.T))
    lam = np.maximum(lam, 1e-12 * max(lam.max(), 1e-300))
    return (Q / lam) @ Q.T


def estimate_window(
    log: FingertipLog, scene: Scene, u0=None, options: WindowOptions | None = None, *, s0=None, progress: bool = False
) -> ObserverResult:
    """Track the contacts over a fingertip log with the moving-horizon estimator (module docstring).

    ``u0 (n, 2)`` chart parameters (rad) or ``s0 (n, 3)`` ray directions: the initial guess (e.g.
    :func:`kincontact.physics.facing_guess`, or a batch identification), loosely weighted by
    ``options.prior_std``; without one, a batch identification over the first ``options.init_window``
    samples (:func:`kincontact.observer.cold_start`). Fingers in the scene's order; twists ``LOCAL_WORLD_ALIGNED``. Returns an
    :class:`~kincontact.observer.ObserverResult` (same layout as :func:`kincontact.observe`) with causal
    estimates; samples before the first fit hold the initial guess (``init["estimated"]`` marks the
    others); ``init["robust_weight"] (m, n)`` holds the final robust weights (one per sample, repeated
    over the fingers; 1 = full weight). ``cycle_time`` holds the wall-clock time per sample (each fit's time spread over the samples
    since the previous one).
    """
    check_log_and_scene(log, scene, "estimate_window")
    opt = WindowOptions() if options is None else check_instance(options, WindowOptions, "estimate_window: options")
    n, m = scene.n, log.m
    init = {"how": "the given initial guess"}
    P0 = np.eye(2 * n) * opt.prior_std**2
    if s0 is None and u0 is None:
        u0, P0, init = cold_start(log, scene, opt.init_window, opt.prior_std)
    if s0 is None:
        u0 = np.asarray(u0, dtype=float)
        if u0.shape != (n, 2) or not np.all(np.isfinite(u0)):
            raise InputError(f"u0: expected finite values of shape ({n}, 2), got shape {u0.shape}")
        s0 = direction_from_params(u0)
    s0 = np.asarray(s0, dtype=float)
    if s0.shape != (n, 3) or not np.all(np.isfinite(s0)) or np.any(np.linalg.norm(s0, axis=-1) == 0):
        raise InputError(f"s0: expected finite non-zero directions of shape ({n}, 3), got shape {s0.shape}")
    s0 = normalize(s0)
    for name in ("window", "fit_rate", "prior_std", "curvature_std"):
        v = getattr(opt, name)
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"WindowOptions.{name}: must be a positive number, got {v}")
    if opt.robust_scale is not None and not (np.isfinite(opt.robust_scale) and opt.robust_scale > 0):
        raise InputError(f"WindowOptions.robust_scale: must be a positive number or None, got {opt.robust_scale}")
    if not (np.isfinite(opt.robust_span) and opt.robust_span >= 0):
        raise InputError(f"WindowOptions.robust_span: must be a non-negative number of seconds, got {opt.robust_span}")
    if opt.stride < 1 or opt.min_samples < 2:
        raise InputError("WindowOptions: stride ≥ 1 and min_samples ≥ 2 are required")

    nk = (1 if opt.shared_curvature else n) if opt.estimate_curvature else 0
    D = 2 * n + nk
    # the sampling interval from the first samples only, so that later samples change nothing before them
    dt_med = float(np.median(np.diff(log.t[:101]))) if m > 1 else 1.0
    dec = max(1, int(round(1.0 / (opt.fit_rate * dt_med))))
    data = _Data(smooth_twists(log, dec), scene)
    grid = np.arange(0, m, dec)
    Wg = max(opt.min_samples, int(round(opt.window / (dec * dt_med))) + 1)
    given_cov = log.twist_cov is not None
    learn_sigma = opt.measurement_std is None and not given_cov
    # noise floor: min_relative_std of the RMS whitened twist of the samples seen so far
    seen_energy = np.cumsum(np.sum(data.pb.z**2, axis=(1, 2)))
    floor_at = lambda j: max(opt.min_relative_std**2 * seen_energy[j] / ((j + 1) * n * 6), 1e-300)  # noqa: E731
    sigma2 = opt.measurement_std**2 if opt.measurement_std is not None else 1.0
    learned = None
    typical = deque(maxlen=ROBUST_MEMORY)  # per-dof costs at the predictions (robust weights' scale)
    half_span = int(round(opt.robust_span / (2 * dec * dt_med)))  # fit samples on either side
    robust_scale2 = lambda j: max(float(np.median(typical)) if typical else sigma2, floor_at(j))  # noqa: E731
    chi_tab = [chi2.ppf(1 - opt.false_alarm, k) for k in range(1, 7 * n)]
    n_free = np.array([ct.n_free for ct in scene.contact_types])
    check = opt.check_consistency and n >= 3
    presence = Presence(n, opt.presence_span, opt.false_alarm, opt.min_inconsistency)
    inc_out = np.ones((m, n), dtype=bool)
    robust = opt.robust_scale is not None and n >= 3

    # arrival prior at grid position ga: mean (s̄, κ̄), information Λ in θ-coordinates about that mean
    ga = 0
    s_bar = s0.copy()
    kap_bar = np.full(nk, float(opt.object_curvature))
    Lam = np.zeros((D, D))
    Lam[: 2 * n, : 2 * n] = np.linalg.inv(P0)
    Lam[2 * n :, 2 * n :] = np.eye(nk) * opt.curvature_std**-2

    S_out = np.repeat(s0[None], m, axis=0)
    K_out = np.full((m, n), float(opt.object_curvature))
    V_out = np.zeros((m, 6))
    cov_out = np.broadcast_to(np.eye(2) * opt.prior_std**2, (m, n, 2, 2)).copy()
    cons = np.ones((m, n), dtype=bool)
    stat_out = np.zeros((m, n))
    it_out = np.zeros(m, dtype=int)
    chi_out = np.zeros(m)
    times = np.zeros(m)
    done = np.zeros(m, dtype=bool)

    ends = list(range(min(opt.min_samples, len(grid)) - 1, len(grid), opt.stride))
    if ends[-1] != len(grid) - 1:
        ends.append(len(grid) - 1)
    it = ends
    if progress:
        from tqdm import tqdm

        it = tqdm(ends, desc="window estimator", unit="fit", leave=False, disable=None)  # none when stderr is not a terminal
    theta = np.zeros(D)
    prev = None  # (fitter, θ, J, grid start, grid end, information divisor τ) of the last fit
    for f, ge in enumerate(it):
        last_fit = f == len(ends) - 1
        t0 = time.perf_counter()
        gs = max(0, ge - Wg + 1)
        if prev is not None and gs > ga:
            s_bar, kap_bar, Lam = _advance_prior(prev, gs, grid, opt, nk)
            ga = gs
            theta = np.zeros(D)
        if learn_sigma:
            sigma2 = max(learned if learned is not None else 0.0, floor_at(grid[ge]))
        fitter = _Fitter(data, opt, s_bar, kap_bar, Lam, sigma2)
        theta, J, ro, iters, cost = fitter.fit(theta, grid[ga : ge + 1])
        # residuals correlated in time (model error) carry less information than as many independent
        # samples: the data's information is divided by their integrated correlation time
        tau = correlation_time(ro.residual[0])
        prev = (fitter, theta, J, ga, ge, tau)
        if robust:  # re-weight the window's samples at the fitted contacts (the fit's own rollout at θ)
            win = grid[ga : ge + 1]
            E = ro.residual[0] / np.sqrt(data.weight[win, :1])  # full weight
            data.weight[win] = _window_weights(E, half_span, opt.robust_scale)[:, None]  # pyright: ignore[reportArgumentType]  # set when robust
        # causal estimates from this fit's state at grid[ge] up to the next fit (full rate), with the
        # consistency test at these predicted contacts (it sets the masks the next fit uses)
        j0 = grid[ge]
        j1 = m - 1 if last_fit else grid[ends[f + 1]]
        s_e, kap_e, T_e = fitter.transport(theta, grid[ga : ge + 1])
        Jdat = J[: (ge - ga + 1) * n * 6]
        P_e = T_e @ _safe_inv(Jdat.T @ Jdat / tau + fitter.Lam) @ T_e.T
        kap_f = (np.clip(kap_e, 0, opt.max_curvature)[fitter.kmap] if nk else np.full(n, float(opt.object_curvature)))
        idx = np.arange(j0, j1 + 1)
        cont = data.rollout(idx, s_e[None], kap_f[None])
        out = idx if last_fit else idx[:-1]  # the next fit's own end sample is its to report
        S_out[out] = cont.s[0, : len(out)]
        V_out[out] = cont.V[0, : len(out)]
        K_out[out] = kap_f
        Eo = tangent_basis(S_out[out])
        Ee = tangent_basis(s_e)
        # the fit takes the contact trajectory inside the window as exact; the process noise the arrival cost
        # assumes between windows applies inside it too: over the window's span and on to each output sample
        q_model = opt.process_std**2 * (data.t[grid[ge]] - data.t[grid[ga]] + data.t[out] - data.t[j0])
        for i in range(n):
            Ti = np.swapaxes(Eo[:, i], -1, -2) @ Ee[i]
            cov_out[out, i] = Ti @ P_e[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] @ np.swapaxes(Ti, -1, -2) + q_model[:, None, None] * np.eye(2)
        it_out[out] = iters
        chi_out[out] = np.sum(cont.residual[0, : len(out)] ** 2, axis=-1) / sigma2
        done[out] = True
        for k, j in enumerate(idx[1:], start=1):
            ev = cont.evs[k]
            Hf, gf, cf = ev.Hf[0, 0], ev.gf[0, 0], ev.cf[0, 0]
            bad = np.zeros(n, dtype=bool)
            if check:
                energy = np.sum(data.one[j].z[0] ** 2, axis=-1)
                bad, stat = classify_fingers(data.t[j], Hf, gf, cf, presence, n_free, sigma2, energy, chi_tab,  # pyright: ignore[reportArgumentType]  # a stamp
                                             opt.min_inconsistency)
                inc = presence.in_contact
                data.mask[j] = (~bad).astype(float)
                inc_out[j] = inc
                cons[j] = ~bad
                stat_out[j] = stat
            keep = ~bad
            dim = 6 * int(keep.sum()) - int(n_free[keep].sum()) - 6
            if (learn_sigma or robust) and dim > 0:  # the consistent fingers' cost at the prediction
                cost = max(subset_cost(Hf, gf, cf, keep)[0], 0.0)
                if robust:
                    data.weight[j] = _robust_weight(cost / (dim * robust_scale2(j)), opt.robust_scale)  # pyright: ignore[reportArgumentType]  # set when robust
                    typical.append(cost / dim)
                if learn_sigma:
                    est = cost / dim
                    a = 1.0 / opt.noise_memory
                    learned = est if learned is None else (1 - a) * learned + a * est
                    sigma2 = max(learned, floor_at(j))
        times[out] = (time.perf_counter() - t0) / max(len(out), 1)

    # a finger out of contact has no contact to report: its held estimate gets the prior's uncertainty
    cov_out[~inc_out] = np.eye(2) * opt.prior_std**2
    E = tangent_basis(S_out)
    c_tip = np.stack([surf.point(S_out[:, i]) for i, surf in enumerate(scene.surfaces)], axis=1)
    nrm_tip = np.stack([surf.normal(c_tip[:, i]) for i, surf in enumerate(scene.surfaces)], axis=1)
    dc = np.stack([surf.point_jacobian(S_out[:, i]) @ E[:, i] for i, surf in enumerate(scene.surfaces)], axis=1)
    point_cov = dc @ cov_out @ np.swapaxes(dc, -1, -2)
    R, p = log.tip_rot, log.tip_pos
    cw = p + np.einsum("mfij,mfj->mfi", R, c_tip)
    nw = np.einsum("mfij,mfj->mfi", R, nrm_tip)
    centroid = p.mean(axis=1)
    w_o = V_out[:, 3:]
    v_o = V_out[:, :3] - cross(w_o, centroid)
    return ObserverResult(
        finger_names=tuple(scene.finger_names),
        t=log.t.copy(),
        s=S_out,
        u=params_from_direction(S_out),
        contact_point_tip=c_tip,
        contact_point_world=cw,
        normal_world=nw,
        point_cov_tip=point_cov,
        object_lin_vel=v_o,
        object_ang_vel=w_o,
        consistent=cons,
        in_contact=inc_out,
        inconsistency=stat_out,
        iterations=it_out,
        curvature=K_out,
        chi2=chi_out,
        cycle_time=times,
        init={
            **init,
            "estimator": "moving horizon",
            "window_samples": Wg,
            "decimation": dec,
            "estimated": done,
            "robust_weight": data.weight.copy(),
        },
    )


def _advance_prior(prev, gs: int, grid: np.ndarray, opt: WindowOptions, nk: int):
    """Arrival prior at grid position ``gs`` from the last fit: the prior there plus the information of the
    samples that leave the window, carried forward by the kinematics, with process noise."""
    fitter, theta, J, ga, ge, tau = prev
    n = fitter.n
    rows = (gs - ga) * n * 6
    Jd = J[:rows]
    P = _safe_inv(Jd.T @ Jd / tau + fitter.Lam)
    s_new, kap_new, T = fitter.transport(theta, grid[ga : gs + 1])
    span = float(fitter.data.t[grid[gs]] - fitter.data.t[grid[ga]])
    q = np.r_[np.full(2 * n, opt.process_std**2 * span), np.full(nk, opt.curvature_process_std**2 * span)]
    Pn = T @ P @ T.T + np.diag(q)
    return s_new, kap_new, _safe_inv(Pn)
