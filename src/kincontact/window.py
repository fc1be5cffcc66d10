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

Levenberg–Marquardt on ``θ`` (:func:`kincontact.solver.minimize`, one trial per iteration) with the exact
Jacobian from the forward sensitivities that the rollout carries (:mod:`kincontact.rollout`, compiled): one
pass over the window gives the residual, its Jacobian and the transport map of the state to any sample,
so the arrival cost needs no rollout of its own. Each fit's solver status is counted in
``init["fit_status"]``. The window slides by ``stride`` samples; each fit warm-starts from the previous
trajectory. The per-sample consistency and contact-presence tests run compiled
(:mod:`kincontact.presence_kernels`) unless ``KINCONTACT_KERNELS=numpy`` selects the reference
(:mod:`kincontact.presence`).

The output is causal: the estimate at sample ``j`` uses samples up to ``j`` only (the last fit's end
state, carried on through the samples since by the same kinematics). The fits use every k-th sample
(``fit_rate``); the causal estimates are produced at the log's full rate.

Conventions: ``docs/conventions.md`` (twists ``LOCAL_WORLD_ALIGNED``, SI units).
"""

from __future__ import annotations

import time
from bisect import bisect_left, insort
from collections import deque
from dataclasses import dataclass

import numpy as np

from ._linalg import chi2_ppf, cross, normalize
from ._validate import check_instance, check_log_and_scene, check_options
from .convexity import mark_undetermined
from .errors import InputError
from .kernels import backend
from .logs import FingertipLog
from .measure import RANK_RTOL, Problem
from .presence import Presence, Separation, classify_fingers, separation_rows, separation_statistics, subset_cost
from .presence_kernels import MAX_FINGERS, CompiledPresence, max_pooled_samples, separation_kernel, subset_cost_kernel
from .result import InitInfo, ObserverResult
from .rollout import RolloutData, Trajectory, rollout
from .scene import Scene
from .signals import running_median
from .solver import LMOptions, minimize
from .start import cold_start
from .surfaces import direction_from_params, params_from_direction, tangent_basis

__all__ = ["WindowOptions", "estimate_window", "smooth_twists", "correlation_time"]

ROBUST_MEMORY = 200
"""Number of recent samples whose median cost per degree of freedom scales the robust weights."""

DAMPING_INIT = 1e-3
"""Initial Levenberg–Marquardt damping of a fit (Marquardt's, relative to the diagonal of ``JᵀJ``; see ``_Fitter.fit``)."""


HINDSIGHT_LEVEL = 0.99
"""χ²(2) quantile outside which a later fit's view of a sample disagrees with what was reported there (as the
cross-check's, :class:`kincontact.crosscheck.CrossCheckOptions`)."""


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
    fit_scale: bool = True
    """Scale each fit's reported covariance (the fit's own and the process noise within the window) by the fit's
    data cost per degree of freedom where that exceeds 1 (:func:`_fit_scale`, ``docs/derivations.md`` §8): residuals
    larger than the noise model explains are model error (an object whose curvature differs between directions,
    soft contacts), and a covariance built from the noise model alone is then too small. The point estimates
    do not change; with σ² estimated online the factor stays near 1. False: the noise model's covariance."""
    max_iter: int = 5
    """Most Levenberg–Marquardt iterations (one trial rollout each) per fit; a fit ends earlier at ``step_tol``."""
    step_tol: float = 1e-5
    """A fit stops after a step below this (rad, or 1/m over the curvature's prior std)."""
    cost_tol: float = 1e-6
    """... or after a step that decreases its cost by less than this fraction (a change far below the noise)."""
    init_window: int = 40
    """Without an initial guess: samples of the batch identification that starts the estimator
    (:func:`kincontact.start.cold_start`)."""
    check_consistency: bool = True
    """Leave out, sample by sample, fingers that the others' contacts do not explain (see the observer)."""
    false_alarm: float = 1e-4
    """False-alarm probability of the consistency test."""
    min_inconsistency: float = 0.01
    """... and the inconsistency must exceed this fraction of the finger's own whitened twist energy (per sample
    and pooled). A lift-off's normal velocity is a small part of a finger's motion at first (1-2 % at 3 mm/s
    in the matrix); the pooled test's comparison with the consistent fingers (``presence_ratio``) keeps model
    errors all fingers show from counting. (The observer's default stays 0.05, its presence ratio 0.)"""
    robust_scale: float | None = 2.0
    """Scale ``c`` of the robust sample weights (with three or more fingers; Geman–McClure,
    ``docs/derivations.md`` §7): a sample counts with the weight ``min(1, (1 + 1/c²)² / (1 + u/c²)²)`` (its
    covariance inflated by the inverse), ``u`` its inconsistency over the typical one: first at the prediction (its cost
    per degree of freedom over the median of recent predictions), then at every fit that contains it (its
    residual averaged over ``robust_span``, over the window's median). A slip burst then pulls the contacts
    little. None: all weights 1."""
    robust_span: float = 0.25
    """Time span (s) over which the re-weighting averages the residuals (0: each sample alone)."""
    probe_every: float = 1.0
    """Every this many seconds of log (0: never) the fit is probed for a second minimum the local fit cannot see:
    each finger's contact displaced by ``probe_angles`` both ways along its least certain tangent direction,
    everything refitted on the window's data alone. A minimum whose data cost is within the χ²(2) 95 %
    quantile of the fit's own adds the difference to the covariance (the data do not decide between them);
    one lower by more than that becomes the estimate. The next probe refits those minima too, from their
    contacts at its window's start: an ambiguity holds until the data decide it."""
    probe_angles: tuple[float, ...] = (0.6, 1.2)
    """Displacements (rad of ray direction) of the probes."""
    hindsight: bool = True
    """Calibrate the reported covariances by the later fits' view of each sample. Every fit re-estimates the
    contacts at its window's first sample from the data since; the re-estimate lies within what was reported
    there as often as the covariance claims if it is honest (the squared Mahalanobis distance of the offset is
    about χ²(2), a little less: the two share data). Per finger, the running median of that distance over
    ``hindsight_span`` above the χ²(2) median scales the covariance up (never down), and an offset outside the
    χ²(2) 0.99 region of the scaled covariance is added to it (``+ e eᵀ``): a contact still converging, or one
    that the next data move to another minimum, is reported as uncertain. The viewing fit's own reports get
    the same factor and offset: two confident answers that contradict each other say nothing about which is
    right (a grasp whose model stops fitting drags the later fits off while the earlier reports were right).
    The points stay causal; the covariance at a sample then rests on up to one window of later data
    (``window``). Chosen on the tuning seeds of the matrix's hardest cell (fast rolling, a never-touching
    finger, 1e-3 rad, no qd: confidently wrong 5.9 % → 0.8 %) over the window's middle (1.6 %); the viewing
    fit's share on the tuning seeds 0-4 and 10-14 of the twelve-cell matrix (confidently wrong on the sphere
    2.4 → 1.4 % and with a lift-off 3.0 → 1.3 % on seeds 10-14, no cell worse)."""
    hindsight_span: float = 1.0
    """Seconds over which the running median of :attr:`hindsight` calibrates the covariance."""
    presence_span: float = 0.1
    """Time span (s) over which the contact-presence test pools each finger's evidence
    (:mod:`kincontact.presence`); a finger out of contact is left out of the fits (its contact moves on
    with its relative twist, as for any finger left out) and reported with the prior's uncertainty."""
    presence_ratio: float = 5.0
    """A finger is out of contact only if its pooled inconsistency is also more than this many times the
    consistent fingers' per degree of freedom (:mod:`kincontact.presence`; 0: no such condition). Chosen on
    the matrix's tuning seeds with ``min_inconsistency=0.01`` and ``reacquire_every=0.2`` against the
    previous defaults (0.05, no ratio, no re-acquisition): lift-offs flagged after 20 / 70 ms (median / max)
    instead of 325 / 395 ms, confidently wrong 0.8 % instead of 6.2 % there and 0.0 % instead of 0.9 % on late
    touches; false alarms 2.1 % instead of 1.0 % without noise (most while a tip slips), and worse under unknown
    1e-3 rad noise with fast rolling and no qd (median 4.3 mm instead of 2.8, confidently wrong 4.6 % instead of
    2.6 %)."""
    reacquire_every: float = 0.2
    """Every this many seconds (0: never) each finger out of contact is refitted as touching over
    the window's last that many seconds and, if that is refused, over the last ``presence_span`` seconds (a
    finger that touched since holds its approach in the longer span: contact seen after 370 ms instead of 170
    on a tuning seed; the shorter alone let too little motion through to take back a finger that an idle one
    had dragged out on the paper scenario) (its contact free, the others' from the fit): within
    ``presence_ratio`` of the others' cost per degree of freedom there, and moving more than the noise
    explains, it is back in at the refitted contact (a finger out of contact is otherwise tested at the
    contact it had, which may be wrong)."""
    remask_after: float | None = 0.1
    """A finger out of contact for this many seconds without a break leaves the fits back to the window's
    start (or its last re-entry), not only from its detection on (None: only from the detection). Under noise
    a lift-off is seen only after up to a few hundred milliseconds, and the samples between, fitted as
    touching, drag the others' contacts along (a finger listed but never touching does the same until it is
    out). The reported estimates stay causal; the later fits use the corrected mask. The wait keeps the
    shortest false alarms (on the matrix's tuning seeds 0-2 most lasted 5-100 ms, the lift-offs 0.7-1.1 s)
    from taking a touching finger's data away. Chosen on tuning seeds 0-4 of fourteen cells against None
    and 0.2 s: with a lift-off under 1e-3 rad confidently wrong 6.1 % (None) → 0.4 % (0.2 s: 0.6 %); fast
    rolling with a never-touching finger, 1e-3 rad and no qd: median 4.6 → 1.8 mm (1.9); the base sphere's
    p90 1.0 → 0.65 mm (1.0); the cylinder's p90 2.6 → 3.1 mm (2.8), at 1e-4 rad confidently wrong 0.0 →
    0.1 % (0.0). 0.2 s also left a synthetic start dragged 14 mm by an idle finger at 1.8 mm for good."""
    slip_in_contact: bool = False
    """True: a finger the presence test finds inconsistent is reported out of contact only if its pooled
    inconsistency is also a separation, a mean normal velocity away from the object, or a pressing into it for
    longer than ``presence_span`` (:class:`kincontact.presence.Separation`, ``docs/derivations.md`` §8);
    otherwise it slips: reported in contact (``in_contact``), left out of the fits (``consistent`` False).
    Off by default: on the matrix's tuning seeds 0-4 it cut the false alarms (without the pressing bound: base
    2.1 to 0.4 %, cylinder 3.9 to 0.8 %, lift-off 2.6 to 0.6 %) but delayed a lift-off whose normal velocity
    pointed into the object for its first 90 ms (lift-off seed 1: reported out after 360-410 ms instead of at
    once). False: every finger the presence test has out is reported out of contact."""
    convexity: float | None = 2.0
    """A finger's reported contact is impossible when another touching finger's contact lies more than this
    many standard deviations behind its tangent plane: no convex object touches both there
    (:mod:`kincontact.convexity`); it is reported undetermined (``init["impossible"]``,
    ``init["undetermined"]``). None: no such test (an object that is not convex). Chosen on tuning seeds 0-4
    and 15-19 of thirteen matrix cells (267 000 in-contact samples): at 2, 0.01 % of the samples within 3 mm of
    the truth were flagged (at 1 standard deviation: 0.7 %), and on the 1e-4 rad cell 569 of its 726 confidently
    wrong samples were (3 standard deviations: 479)."""
    max_point_std: float | None = 0.25
    """A contact whose point standard deviation along some direction exceeds this fraction of the tip's size
    is reported undetermined (``init["undetermined"]``, :func:`kincontact.convexity.mark_undetermined`): its
    covariance's tangent plane does not reach around the tip (the cold start's threshold,
    :class:`kincontact.start.StartOptions`). None: not marked. On tuning seeds 15-19 (fourteen cells) with the
    convexity test, 0.25 against 0.5: confidently wrong 0.5 % against 0.9 % at 1e-4 rad and 2.1 % against
    3.2 % with a lift-off under 1e-3 rad (1.4 % and 3.7 % without it), for undetermined shares of 22 % against
    13 % without noise and 70 % against 37 % at 1e-3 rad."""

    def __post_init__(self):  # every field checked by its type (kincontact._validate.check_options)
        check_options(
            self,
            nonnegative=(
                "process_std",
                "curvature_process_std",
                "min_relative_std",
                "step_tol",
                "cost_tol",
                "min_inconsistency",
                "robust_span",
                "presence_span",
                "presence_ratio",
                "reacquire_every",
                "remask_after",
                "probe_every",
                "hindsight_span",
                "convexity",
                "max_point_std",
            ),
            real=("object_curvature",),
            probability=("false_alarm",),
        )
        if not all(isinstance(a, (int, float)) and np.isfinite(a) and a > 0 for a in self.probe_angles):
            raise InputError(f"WindowOptions.probe_angles: expected positive angles in rad, got {self.probe_angles!r}")


def _separation_rows(data: "_Data", idx: np.ndarray, s: np.ndarray, scene: Scene):
    """The whitened normal-velocity rows (:func:`kincontact.presence.separation_rows`) of the samples ``idx (W,)``
    at the contacts ``s (W, n, 3)`` (ray directions, tip), with the rollout's mask and robust weights:
    ``(a (W, n, 6), b (W, n))``."""
    c = np.stack([surf.point(s[:, i]) for i, surf in enumerate(scene.surfaces)], axis=1)
    nt = np.stack([surf.normal(c[:, i]) for i, surf in enumerate(scene.surfaces)], axis=1)
    R = data.rd.R[idx]
    d = np.einsum("wfij,wfj->wfi", R, c)
    nw = np.einsum("wfij,wfj->wfi", R, nt)
    sw = np.sqrt(data.weight[idx]) * data.mask[idx]
    a, b = separation_rows(data.rd.W[idx], data.rd.A[idx], data.rd.z[idx], d, nw)
    return np.ascontiguousarray(a * sw[..., None]), np.ascontiguousarray(b * sw)


# ---- the window's fits ------------------------------------------------------------------------------------
class _Data:
    """The log in the rollout's layout (built once); ``mask`` and ``weight`` are the rollout's mutable per-sample
    arrays (fingers left out by the consistency test; robust weights in (0, 1], covariance inflated by 1/weight)."""

    def __init__(self, log: FingertipLog, sc: Scene):
        self.sc = sc
        self.pb = Problem.from_log(log, sc)
        self.t = log.t
        self.rd = RolloutData.from_problem(self.pb, log.t, log.twists)
        self.mask = self.rd.mask
        self.weight = self.rd.weight

    def rollout(self, idx: np.ndarray, s0: np.ndarray, kappa: np.ndarray, ds0=None, dkappa=None) -> Trajectory:
        """Carry contacts ``s0 (n, 3)`` at sample ``idx[0]`` through the samples ``idx`` (increasing) with
        curvatures ``kappa (n,)`` (:func:`kincontact.rollout.rollout`; with sensitivities given ``ds0, dkappa``)."""
        return rollout(self.rd, idx, s0, kappa, ds0, dkappa)


class _Fitter:
    """Parameters ``θ = (δ (2n), κ (n_κ))`` about a reference ``s̄ (n, 3)`` and the arrival prior on them.

    """

    def __init__(self, data: _Data, opt: WindowOptions, s_ref: np.ndarray, kappa_ref: np.ndarray, Lam: np.ndarray, sigma2: float):
        """``kappa_ref``: the curvature state's reference (size ``n_κ``; empty: the fixed ``opt.object_curvature``)."""
        self.data, self.opt = data, opt
        n = data.sc.n
        self.n = n
        self.nk = kappa_ref.size
        self.s_ref = s_ref
        self.E_ref = tangent_basis(s_ref)
        self.kappa_ref = kappa_ref
        self.Lam = Lam
        self.Lc = np.linalg.cholesky(0.5 * (Lam + Lam.T)).T  # prior residual Lc θ
        self.sigma = np.sqrt(sigma2)
        self.kmap = np.zeros(n, dtype=int) if self.nk == 1 else np.arange(n)
        # the curvatures' derivatives do not depend on θ (the fit keeps θ inside the bounds, _Fitter.fit, so the
        # clip is inactive: derivative 1); the rollout only reads them
        self._dk = np.zeros((n, self.D))
        if self.nk:
            self._dk[np.arange(n), 2 * n + self.kmap] = 1.0
        self._rows = np.arange(n)
        # per-evaluation constants (a fit evaluates a few times; numpy calls dominate at these sizes)
        self._E0 = np.ascontiguousarray(self.E_ref[..., 0])
        self._E1 = np.ascontiguousarray(self.E_ref[..., 1])
        self._LtL = self.Lc.T @ self.Lc  # the prior's information as the residual Lc θ carries it

    @property
    def D(self) -> int:
        return 2 * self.n + self.nk

    def start(self, theta: np.ndarray):
        """``θ (D,)`` → contacts ``s0 (n, 3)``, curvatures per contact ``(n,)`` and their derivatives
        ``(n, 3, D)``, ``(n, D)`` (the rollout's sensitivities at the window's first sample)."""
        n, D = self.n, self.D
        d0, d1 = theta[0 : 2 * n : 2, None], theta[1 : 2 * n : 2, None]
        E0, E1 = self._E0, self._E1
        x = self.s_ref + (E0 * d0 + E1 * d1)
        xn = np.sqrt((x * x).sum(axis=1))[:, None]
        s = x / xn
        ds = np.zeros((n, 3, D))
        # d normalise(s̄ + E δ) = (I - s sᵀ) E dδ / |s̄ + E δ|, finger i's block in columns 2i, 2i + 1
        r = self._rows
        ds[r, :, 2 * r] = (E0 - s * (s * E0).sum(axis=1)[:, None]) / xn
        ds[r, :, 2 * r + 1] = (E1 - s * (s * E1).sum(axis=1)[:, None]) / xn
        if self.nk:
            kap = np.clip(self.kappa_ref + theta[2 * n :], 0.0, self.opt.max_curvature)[self.kmap]
        else:
            kap = np.full(n, float(self.opt.object_curvature))
        return s, kap, ds, self._dk

    def coordinates(self, s: np.ndarray, kappa: np.ndarray) -> np.ndarray | None:
        """The inverse of :meth:`start`: ``θ`` of the contacts ``s (n, 3)`` (unit rays) and the curvature state
        ``kappa (n_κ,)``; None if a contact is more than ~84° from its reference (outside the chart)."""
        n = self.n
        c = np.sum(s * self.s_ref, axis=1)
        if not np.all(c > 0.1):
            return None
        x = s / c[:, None]  # s̄ + E δ, up to the normalisation
        theta = np.zeros(self.D)
        theta[0 : 2 * n : 2] = np.sum(x * self._E0, axis=1)
        theta[1 : 2 * n : 2] = np.sum(x * self._E1, axis=1)
        if self.nk:
            theta[2 * n :] = np.asarray(kappa, float) - self.kappa_ref
        return theta

    def trajectory(self, theta: np.ndarray, idx: np.ndarray) -> Trajectory:
        """The rollout from ``θ`` through the samples ``idx``, with its sensitivities to ``θ``."""
        return self.data.rollout(idx, *self.start(theta))

    def residual_jacobian(self, theta: np.ndarray, tr: Trajectory):
        """Residual (data over σ, then the prior ``Lc θ``) and its exact Jacobian w.r.t. ``θ`` from the rollout ``tr``."""
        D = self.D
        r = np.concatenate([tr.residual.ravel() / self.sigma, self.Lc @ theta])
        J = np.concatenate([tr.dresidual.reshape(-1, D) / self.sigma, self.Lc])  # pyright: ignore[reportOptionalMemberAccess]  # with sensitivities
        return r, J

    def cost(self, theta: np.ndarray, tr: Trajectory) -> float:
        """``½ |r|²`` of :meth:`residual_jacobian`'s residual (the rollout ``tr`` from ``θ``; sensitivities not needed)."""
        rd = tr.residual.ravel()
        pr = self.Lc @ theta
        return 0.5 * (float(rd @ rd) / (self.sigma * self.sigma) + float(pr @ pr))

    def normal(self, theta: np.ndarray, tr: Trajectory):
        """The cost ``½ |r|²`` of :meth:`residual_jacobian`'s residual, its gradient ``Jᵀr`` and Gauss–Newton
        Hessian ``JᵀJ`` w.r.t. ``θ``, without forming ``J`` (data and prior parts summed)."""
        rd = tr.residual.ravel()
        Jd = tr.dresidual.reshape(rd.size, -1)  # pyright: ignore[reportOptionalMemberAccess]  # with sensitivities
        w = 1.0 / (self.sigma * self.sigma)
        f = self.cost(theta, tr)
        g = (Jd.T @ rd) * w + self._LtL @ theta
        H = (Jd.T @ Jd) * w + self._LtL
        return f, g, H

    def fit(self, theta0: np.ndarray, idx: np.ndarray, jacobian: bool = True):
        """Levenberg–Marquardt (:func:`kincontact.solver.minimize`, one trial rollout per iteration) from ``θ0``;
        returns ``(θ, J, trajectory at θ, solver result)`` with ``J`` the exact Jacobian at ``θ``. ``jacobian=False``
        (a caller that needs only ``θ`` and the residual): the last trial that ``max_iter`` allows rolls out without
        sensitivities (``minimize(cost=)``), and ``J`` is None when it is the answer.

        The solver works in ``x = θ ⊘ c``, ``c`` the Jacobian's column norms at ``θ0`` (Jacobi scaling): its damping
        ``λ`` (relative to the mean diagonal) then acts on every direction alike, as Marquardt's ``λ diag(JᵀJ)``
        does, so that the weakly observed directions are not stalled by the well observed ones. Its step
        tolerance is the one of ``opt.step_tol`` (rad, curvature over its prior std) in these coordinates. The
        solver gets the normal equations (:meth:`normal`): ``J`` is formed once, at the end."""
        opt = self.opt
        n, D = self.n, self.D
        seen: dict[bytes, tuple] = {}

        def evaluate(theta):
            tr = self.trajectory(theta, idx)
            return (theta, *self.normal(theta, tr), tr)

        hit0 = evaluate(theta0)
        col = np.sqrt(np.maximum(np.diag(hit0[3]), 0.0))  # the column norms of J
        col = np.where(col > 0, col, 1.0)
        sc = 1.0 / col
        scc = np.outer(sc, sc)
        x0 = theta0 / sc
        seen[x0.tobytes()] = hit0
        lo = (0.0 - self.kappa_ref) / sc[2 * n :]
        hi = (opt.max_curvature - self.kappa_ref) / sc[2 * n :]

        def fun(x):
            hit = seen.get(x.tobytes())
            if hit is None:
                hit = evaluate(x * sc)
                seen[x.tobytes()] = hit
            return hit[1], hit[2] * sc, hit[3] * scc

        def cost(x):  # the cost alone (a rollout without sensitivities), for the last trial
            theta = x * sc
            tr = self.data.rollout(idx, *self.start(theta)[:2])
            f = self.cost(theta, tr)
            seen[x.tobytes()] = (theta, f, None, None, tr)
            return f

        def step(x, d):  # keep the curvature inside its bounds
            y = x + d
            if self.nk:
                y[2 * n :] = np.clip(y[2 * n :], lo, hi)
            return y

        # |Δx_k| < tol' for all k implies |Δθ_k| / unit_k < step_tol (unit: 1 rad, or the curvature's prior std)
        unit = np.ones(D)
        unit[2 * n :] = max(opt.curvature_std, 1e-9)
        tol = opt.step_tol * float(np.min(unit / sc))
        lm = LMOptions(max_iter=opt.max_iter, step_tol=tol, cost_tol=opt.cost_tol, damping_init=DAMPING_INIT)
        res = minimize(fun, x0, form="normal", retract=step, options=lm, cost=None if jacobian else cost)
        theta, *_, tr = seen[np.asarray(res.x, dtype=float).tobytes()]
        J = self.residual_jacobian(theta, tr)[1] if tr.dresidual is not None else None
        return theta, J, tr, res

    def transport(self, theta: np.ndarray, tr: Trajectory, k: int):
        """State at the rollout's ``k``-th sample carried from ``θ`` at its first: ``(s (n, 3), κ (n_κ), T)`` with
        ``T (D, D)`` the derivative of its tangent coordinates (about ``s``) and curvatures w.r.t. ``θ``."""
        n, D = self.n, self.D
        s = tr.s[k]
        E = tangent_basis(s)
        T = np.zeros((D, D))
        T[: 2 * n] = np.einsum("fia,fid->fad", E, tr.ds[k]).reshape(2 * n, D)  # pyright: ignore[reportOptionalSubscript]  # with sensitivities
        T[2 * n :, 2 * n :] = np.eye(self.nk)
        kap_new = np.clip(self.kappa_ref + theta[2 * n :], 0.0, self.opt.max_curvature)
        return s, kap_new, T


class _RunningMedian:
    """Median of the last ``size`` values added (a sorted copy kept beside them: no sort per query)."""

    def __init__(self, size: int):
        self._recent: deque = deque()
        self._sorted: list[float] = []
        self._size = size

    def __len__(self) -> int:
        return len(self._sorted)

    def append(self, x: float) -> None:
        x = float(x)
        if len(self._recent) == self._size:
            del self._sorted[bisect_left(self._sorted, self._recent.popleft())]
        self._recent.append(x)
        insort(self._sorted, x)

    def median(self) -> float:
        """As ``np.median`` of the values (the mean of the middle two for an even count)."""
        v, k = self._sorted, len(self._sorted)
        return v[k // 2] if k % 2 else (v[k // 2 - 1] + v[k // 2]) / 2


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
    # the typical inconsistency among the samples with data: samples whose fingers are all left out have none,
    # and where they were the majority a zero median made every other sample's weight 0
    used = np.sum(E * E, axis=1) > 0
    if not used.any():
        return np.ones(len(rho))
    return _robust_weight(rho / max(float(np.median(rho[used])), 1e-300), c)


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


def _fit_scale(residual: np.ndarray, mask: np.ndarray, n_free: np.ndarray, D: int, sigma2: float) -> float:
    """Goodness-of-fit factor (≥ 1) of a window fit: its data cost ``Σ |e|² / σ²`` over its degrees of freedom,
    1 where that is below 1 or the fit has none. ``residual (W, n, 6)``: the fit's whitened residuals (mask and
    robust weights applied); ``mask (W, n)``: the fingers each sample used; ``n_free (n,)``; ``D``: the fit's
    parameters. A sample with fingers ``F`` in use has ``Σ_F (6 - n_free) - 6`` degrees of freedom (their
    twists less the object twist and the contacts' free velocities): the rank of its residual."""
    per_sample = (np.asarray(mask) > 0) @ (6 - np.asarray(n_free)) - 6
    dof = float(np.sum(np.maximum(per_sample, 0))) - D
    if dof <= 0:
        return 1.0
    return max(1.0, float(np.sum(residual * residual)) / (sigma2 * dof))


def _hindsight(t: np.ndarray, j: np.ndarray, s_late: np.ndarray, S: np.ndarray, cov: np.ndarray, inc: np.ndarray, span: float,
               own: np.ndarray | None = None) -> dict:
    """The covariance calibration of :attr:`WindowOptions.hindsight`. ``t (m,)`` s; ``j (k,)``: increasing samples
    (the fits' window starts, at the fit rate), ``s_late (k, n, 3)`` the later fits' contacts there (unit rays); ``S (m, n,
    3)``, ``cov (m, n, 2, 2)``: the reported rays and their covariance (tangent coordinates, rad²); ``inc (m,
    n)``: in contact; ``own (k, 2)``: the first and last sample each viewing fit reported itself. Returns
    ``scale (m, n)`` (≥ 1), ``added (m, n, 2, 2)`` (the offsets outside the scaled region, each held until the
    next view and on the viewing fit's own samples) and ``disagree (m, n)``."""
    m, n = inc.shape
    E = tangent_basis(S[j])  # (k, n, 3, 2)
    e = np.einsum("kfia,kfi->kfa", E, s_late - S[j])  # the offsets in the reported rays' tangent planes
    C = cov[j]
    ok = inc[j] & np.all(np.isfinite(C), axis=(-2, -1))
    det = C[..., 0, 0] * C[..., 1, 1] - C[..., 0, 1] * C[..., 1, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (C[..., 1, 1] * e[..., 0] ** 2 - 2 * C[..., 0, 1] * e[..., 0] * e[..., 1] + C[..., 0, 0] * e[..., 1] ** 2) / det
    d2 = np.where(ok & (det > 0), q, np.nan)
    step = float(np.median(np.diff(t[j]))) if len(j) > 1 else 1.0  # the views' spacing (s)
    k = max(1, int(round(span / max(step, 1e-12))))
    ref = chi2_ppf(0.5, 2)
    scale = np.ones((m, n))
    added = np.zeros((m, n, 2, 2))
    disagree = np.zeros((m, n), dtype=bool)
    at = np.arange(m)
    for i in range(n):
        med = running_median(np.minimum(d2[:, i], 1e12), k) / ref
        f = np.maximum(1.0, np.where(np.isfinite(med), med, 1.0))
        scale[:, i] = np.interp(at, j, f)  # between views' factors, each ≥ 1
        if own is not None:  # the viewing fits' own reports: which of the two answers is right the data do not say
            for a in np.flatnonzero(f > 1.0):
                rows = slice(own[a, 0], own[a, 1] + 1)
                scale[rows, i] = np.maximum(scale[rows, i], f[a])
        out = np.flatnonzero(np.nan_to_num(d2[:, i], nan=0.0) / f > chi2_ppf(HINDSIGHT_LEVEL, 2))
        for a in out:  # held until the next view, carried to each sample's tangent plane
            d3 = E[a, i] @ e[a, i]
            # two confident answers that contradict each other: at most one is right, so the viewing fit's
            # own reports get the offset too (a fit that the data moved to another minimum says so)
            spans = [(j[a], j[a + 1] if a + 1 < len(j) else m)] + ([(own[a, 0], own[a, 1] + 1)] if own is not None else [])
            for lo, hi in spans:
                rows = np.arange(lo, hi)
                ea = np.einsum("kia,i->ka", tangent_basis(S[rows, i]), d3)
                A = ea[:, :, None] * ea[:, None, :]
                wider = np.trace(A, axis1=-2, axis2=-1) > np.trace(added[rows, i], axis1=-2, axis2=-1)
                added[rows[wider], i] = A[wider]
                disagree[rows, i] = True
    return {"scale": scale, "added": added, "disagree": disagree}


def _safe_inv(H: np.ndarray) -> np.ndarray:
    lam, Q = np.linalg.eigh(0.5 * (H + H.T))
    lam = np.maximum(lam, 1e-12 * max(lam.max(), 1e-300))
    return (Q / lam) @ Q.T


def estimate_window(
    log: FingertipLog, scene: Scene, u0=None, options: WindowOptions | None = None, *, s0=None, progress: bool = False
) -> ObserverResult:
    """Track the contacts over a fingertip log with the moving-horizon estimator (module docstring).

    ``u0 (n, 2)`` chart parameters (rad) or ``s0 (n, 3)`` ray directions: the initial guess (e.g.
    :func:`kincontact.sim.validation.facing_guess`, or a batch identification), loosely weighted by
    ``options.prior_std``; without one, a batch identification over the first ``options.init_window``
    samples (:func:`kincontact.start.cold_start`). Fingers in the scene's order; twists ``LOCAL_WORLD_ALIGNED``. Returns an
    :class:`~kincontact.result.ObserverResult` (same layout as :func:`kincontact.observe`) with causal
    estimates; samples before the first fit hold the initial guess (``init["estimated"]`` marks the
    others); ``init["robust_weight"] (m, n)`` holds the final robust weights (one per sample, repeated
    over the fingers; 1 = full weight), ``init["fit_scale"] (m,)`` the goodness-of-fit factor (≥ 1) of each
    sample's covariance (:attr:`WindowOptions.fit_scale`), ``init["remasked_samples"]`` how many finger samples
    left the fits after the fact (:attr:`WindowOptions.remask_after`). ``cycle_time`` holds the wall-clock time per sample
    (each fit's time spread over the samples since the previous one).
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
    typical = _RunningMedian(ROBUST_MEMORY)  # per-dof costs at the predictions (robust weights' scale)
    half_span = int(round(opt.robust_span / (2 * dec * dt_med)))  # fit samples on either side
    robust_scale2 = lambda j: max(typical.median() if len(typical) else sigma2, floor_at(j))  # noqa: E731
    chi_tab = list(chi2_ppf(1 - opt.false_alarm, np.arange(1, 7 * n)))
    n_free = np.array([ct.n_free for ct in scene.contact_types])
    check = opt.check_consistency and n >= 3
    # the per-sample tests compiled (kincontact.presence_kernels) unless KINCONTACT_KERNELS=numpy selects the reference
    compiled = backend() == "numba" and n <= MAX_FINGERS
    if compiled:
        presence = CompiledPresence(n, opt.presence_span, opt.false_alarm, opt.min_inconsistency, n_free,
                                    max_pooled_samples(data.t, opt.presence_span), opt.presence_ratio)
    else:
        presence = Presence(n, opt.presence_span, opt.false_alarm, opt.presence_ratio, opt.min_inconsistency)
    # a finger the presence test has out: separated (out of contact) or slipping (in contact, out of the fits)
    separation = Separation(n, opt.presence_span, opt.false_alarm, opt.presence_ratio) if opt.slip_in_contact else None
    sep_away, sep_dof = np.zeros(n), np.zeros(n, dtype=np.int64)
    energy_all = np.sum(data.pb.z**2, axis=-1)  # (m, n) each finger's whitened twist energy
    inc_out = np.ones((m, n), dtype=bool)
    robust = opt.robust_scale is not None and n >= 3
    # a finger the cold start found out of contact is kept out of the samples before the first presence
    # verdict (the first fit's): fitted as touching, its free motion would drag the others' contacts there
    out0 = [scene.finger_names.index(f) for f in init.get("out_at_start", None) or [] if f in scene.finger_names]
    if out0 and check:
        first = grid[min(opt.min_samples, len(grid)) - 1]
        data.mask[: first + 1, out0] = 0.0
        inc_out[: first + 1, out0] = False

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
    scale_out = np.ones(m)  # the goodness-of-fit factor of each sample's covariance

    ends = list(range(min(opt.min_samples, len(grid)) - 1, len(grid), opt.stride))
    if ends[-1] != len(grid) - 1:
        ends.append(len(grid) - 1)
    it = ends
    if progress:
        from tqdm import tqdm

        it = tqdm(ends, desc="window estimator", unit="fit", leave=False, disable=None)  # none when stderr is not a terminal
    theta = np.zeros(D)
    next_probe = data.t[0]  # the first fit with enough samples is probed, then every probe_every
    next_reacquire = data.t[0]
    n_reacquire = reinstated = 0
    joined = np.zeros(n, dtype=int)  # the sample each finger last came (back) into contact (opt.remask_after)
    left = np.full(n, -1)  # the sample each finger went out of contact, until its remasking (-1: none pending)
    remasked = 0
    n_probes = 0
    switched = 0
    prev = None  # (fitter, θ, J, grid start, grid end, information divisor τ, trajectory) of the last fit
    amb = np.zeros((n, 2, 2))  # the last probe's ambiguity per finger (tangent coordinates at its fit's end)
    alts: list = []  # the last probe's other minima within its tolerance, re-tested by the next probe
    amb_basis = np.zeros((n, 3, 2))
    statuses: dict[str, int] = {}  # how the fits ended (kincontact.solver.Status values) and how often
    look_j: list[int] = []  # samples at the fits' window starts (opt.hindsight) and the fits' contacts there
    look_s: list[np.ndarray] = []
    look_own: list[tuple[int, int]] = []  # the samples each of those fits reports itself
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
        theta, J, ro, lm = fitter.fit(theta, grid[ga : ge + 1])
        P_amb = None
        if opt.probe_every > 0 and ge - ga + 1 >= opt.min_samples and data.t[grid[ge]] >= next_probe:
            next_probe = data.t[grid[ge]] + opt.probe_every
            tau_fit = correlation_time(ro.residual.reshape(ge - ga + 1, n * 6))
            P_amb, better, fits, alts = _probe(fitter, theta, J, grid[ga : ge + 1], opt, tau_fit, alts)  # pyright: ignore[reportArgumentType]  # J: fitted with the Jacobian
            n_probes += fits
            if better is not None:  # a lower minimum: the prior did not know the ambiguity, refit from there
                dlt = better - theta
                fitter = _Fitter(data, opt, s_bar, kap_bar, _safe_inv(_safe_inv(Lam) + np.outer(dlt, dlt)), sigma2)
                theta, J, ro, lm = fitter.fit(better, grid[ga : ge + 1])
                switched += 1
        if check and opt.reacquire_every > 0 and not presence.in_contact.all() and data.t[grid[ge]] >= next_reacquire:
            next_reacquire = data.t[grid[ge]] + opt.reacquire_every
            for i in np.flatnonzero(~presence.in_contact):
                found = _reacquire(fitter, theta, ro.residual, grid[ga : ge + 1], int(i), opt, n_free)
                n_reacquire += 1
                if found is not None:  # consistent at a refitted contact: back in, the fit is this one
                    fitter, theta, J, ro, lm = found
                    presence.reinstate(int(i))
                    reinstated += 1
        iters = lm.iterations
        statuses[lm.status.value] = statuses.get(lm.status.value, 0) + 1
        Wf = ge - ga + 1
        res_w = ro.residual.reshape(Wf, n * 6)
        # residuals correlated in time (model error) carry less information than as many independent
        # samples: the data's information is divided by their integrated correlation time
        tau = correlation_time(res_w)
        prev = (fitter, theta, J, ga, ge, tau, ro)
        # this fit reports the samples j0 .. j1 (j1 itself only as the last fit: it is the next fit's end)
        j0 = grid[ge]
        j1 = m - 1 if last_fit else grid[ends[f + 1]]
        if opt.hindsight and ga < ge and done[grid[ga]]:  # this fit's view of an earlier fit's output sample
            look_j.append(int(grid[ga]))
            look_s.append(np.array(ro.s[0]))
            look_own.append((int(j0), int(j1 if last_fit else j1 - 1)))
        if robust:  # re-weight the window's samples at the fitted contacts (the fit's own rollout at θ)
            win = grid[ga : ge + 1]
            w_win = data.weight[win, :1]
            E = np.divide(res_w, np.sqrt(w_win), out=np.zeros_like(res_w), where=w_win > 0)  # full weight
            data.weight[win] = _window_weights(E, half_span, opt.robust_scale)[:, None]  # pyright: ignore[reportArgumentType]  # set when robust
        # causal estimates from this fit's state at grid[ge] up to the next fit (full rate), with the
        # consistency test at these predicted contacts (it sets the masks the next fit uses)
        s_e, kap_e, T_e = fitter.transport(theta, ro, Wf - 1)
        Jdat = J[: (ge - ga + 1) * n * 6]
        # residuals above what the noise model explains (model error) widen the reported covariance alike
        scale = _fit_scale(ro.residual, data.mask[grid[ga : ge + 1]], n_free, D, sigma2) if opt.fit_scale else 1.0
        P_e = scale * (T_e @ _safe_inv(Jdat.T @ Jdat / tau + fitter.Lam) @ T_e.T)
        if P_amb is not None:  # a probe ran: its ambiguity holds until the next one
            A = T_e @ P_amb @ T_e.T
            amb = np.stack([A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] for i in range(n)])
            amb_basis = tangent_basis(s_e)
        kap_f = (np.clip(kap_e, 0, opt.max_curvature)[fitter.kmap] if nk else np.full(n, float(opt.object_curvature)))
        idx = np.arange(j0, j1 + 1)
        cont = data.rollout(idx, s_e, kap_f)
        out = idx if last_fit else idx[:-1]  # the next fit's own end sample is its to report
        S_out[out] = cont.s[: len(out)]
        V_out[out] = cont.V[: len(out)]
        K_out[out] = kap_f
        Eo = tangent_basis(S_out[out])
        Ee = tangent_basis(s_e)
        # the fit takes the contact trajectory inside the window as exact; the process noise the arrival cost
        # assumes between windows applies inside it too: over the window's span and on to each output sample
        q_model = scale * opt.process_std**2 * (data.t[grid[ge]] - data.t[grid[ga]] + data.t[out] - data.t[j0])
        for i in range(n):
            Ti = np.swapaxes(Eo[:, i], -1, -2) @ Ee[i]
            cov_out[out, i] = Ti @ P_e[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] @ np.swapaxes(Ti, -1, -2) + q_model[:, None, None] * np.eye(2)
            if amb[i].any():  # carried to the output's tangent plane from the probe's
                Ta = np.swapaxes(Eo[:, i], -1, -2) @ amb_basis[i]
                cov_out[out, i] += Ta @ amb[i] @ np.swapaxes(Ta, -1, -2)
        it_out[out] = iters
        scale_out[out] = scale
        chi_out[out] = np.sum(cont.residual[: len(out)] ** 2, axis=(-2, -1)) / sigma2
        done[out] = True
        if check and separation is not None:  # each finger's normal-velocity row at the predicted contacts
            sep_a, sep_b = _separation_rows(data, idx, cont.s, scene)
        for k, j in enumerate(idx[1:], start=1):
            Hf, gf, cf = cont.Hf[k], cont.gf[k], cont.cf[k]
            bad = np.zeros(n, dtype=bool)
            cost = None  # the consistent fingers' cost at the prediction (the compiled test gives it)
            if check:
                energy = energy_all[j]
                if isinstance(presence, CompiledPresence):
                    bad, stat, cost, _ = presence.step(float(data.t[j]), Hf, gf, cf, sigma2, energy)
                else:
                    bad, stat = classify_fingers(data.t[j], Hf, gf, cf, presence, n_free, sigma2, energy, chi_tab,  # pyright: ignore[reportArgumentType]  # a stamp
                                                 opt.min_inconsistency)
                inc = presence.in_contact
                if separation is not None:
                    if compiled:
                        separation_kernel(Hf, gf, cf, ~bad, sep_a[k], sep_b[k], sigma2, RANK_RTOL, sep_away, sep_dof)  # pyright: ignore[reportPossiblyUnbound]  # set with separation
                    else:
                        sep_away, sep_dof = separation_statistics(Hf, gf, cf, ~bad, sep_a[k], sep_b[k], sigma2)  # pyright: ignore[reportPossiblyUnbound]
                    inc = separation.update(float(data.t[j]), sep_away, sep_dof, presence.last_scale, inc)
                data.mask[j] = (~bad).astype(float)
                if opt.remask_after is not None:  # out for long enough: the finger leaves the window's fits altogether
                    left[inc_out[j - 1] & ~inc] = j
                    for i in np.flatnonzero(~inc & (left >= 0) & (data.t[j] - data.t[np.maximum(left, 0)] >= opt.remask_after)):
                        lo = max(int(grid[ga]), int(joined[i]))
                        data.mask[lo : left[i], i] = 0.0
                        remasked += max(int(left[i]) - lo, 0)
                        left[i] = -1
                    left[inc] = -1
                joined[inc & ~inc_out[j - 1]] = j
                inc_out[j] = inc
                cons[j] = ~bad
                stat_out[j] = stat
            keep = ~bad
            dim = 6 * int(keep.sum()) - int(n_free[keep].sum()) - 6
            if (learn_sigma or robust) and dim > 0:  # the consistent fingers' cost at the prediction
                if cost is None:
                    cost = subset_cost_kernel(Hf, gf, cf, keep, RANK_RTOL)[0] if compiled else subset_cost(Hf, gf, cf, keep)[0]
                cost = max(cost, 0.0)
                if robust:
                    data.weight[j] = _robust_weight(cost / (dim * robust_scale2(j)), opt.robust_scale)  # pyright: ignore[reportArgumentType]  # set when robust
                    typical.append(cost / dim)
                if learn_sigma:
                    est = cost / dim
                    a = 1.0 / opt.noise_memory
                    learned = est if learned is None else (1 - a) * learned + a * est
                    sigma2 = max(learned, floor_at(j))
        times[out] = (time.perf_counter() - t0) / max(len(out), 1)

    hind = None
    if look_j:
        hind = _hindsight(data.t, np.array(look_j), np.stack(look_s), S_out, cov_out, inc_out, opt.hindsight_span,
                          np.array(look_own))
        cov_out = cov_out * hind["scale"][..., None, None] + hind["added"]
    # a finger out of contact has no contact to report: its held estimate gets the prior's uncertainty
    cov_out[~inc_out] = np.eye(2) * opt.prior_std**2
    c_tip = np.stack([surf.point(S_out[:, i]) for i, surf in enumerate(scene.surfaces)], axis=1)
    nrm_tip = np.stack([surf.normal(c_tip[:, i]) for i, surf in enumerate(scene.surfaces)], axis=1)
    E = tangent_basis(S_out)
    dc = np.stack([surf.point_jacobian(S_out[:, i]) @ E[:, i] for i, surf in enumerate(scene.surfaces)], axis=1)
    point_cov = dc @ cov_out @ np.swapaxes(dc, -1, -2)
    R, p = log.tip_rot, log.tip_pos
    cw = p + np.einsum("mfij,mfj->mfi", R, c_tip)
    nw = np.einsum("mfij,mfj->mfi", R, nrm_tip)
    centroid = p.mean(axis=1)
    w_o = V_out[:, 3:]
    v_o = V_out[:, :3] - cross(w_o, centroid)
    res = ObserverResult(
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
        init=InitInfo.from_dict({
            **init,
            "estimator": "moving horizon",
            "window_samples": Wg,
            "decimation": dec,
            "estimated": done,
            "robust_weight": data.weight.copy(),
            "fit_status": statuses,
            "probe_fits": n_probes,
            "probe_switches": switched,
            "reacquire_fits": n_reacquire,
            "remasked_samples": remasked,
            "reinstated": reinstated,
            "fit_scale": scale_out,
            "hindsight_scale": hind["scale"] if hind is not None else np.ones((m, n)),
            "hindsight_disagree": hind["disagree"] if hind is not None else np.zeros((m, n), dtype=bool),
        }),
    )
    mark_undetermined(res, scene, R, opt.convexity, opt.max_point_std)
    return res


def _probe(fitter: _Fitter, theta: np.ndarray, J: np.ndarray, idx: np.ndarray, opt: WindowOptions, tau: float = 1.0,
           carried: list | None = None):
    """Second minima of the window's data cost around the fit ``θ`` (``WindowOptions.probe_every``).

    The fits run on the window's data alone (the arrival prior reduced to a weak one: it was built at the
    current minimum and would hide the others). Returns ``(P_amb (D, D), better, fits)``: the covariance to add in
    θ-coordinates (per finger the largest outer product of the contact differences to the minima within the
    χ²(2) 95 % quantile of the data cost; zero when none) and the θ of a minimum lower by more than that
    quantile (None when there is none), the number of probe fits run, and the minima that set the ambiguity
    (per finger the one farthest from the fit, each once) as ``(sample indices, contacts (k, n, 3),
    curvatures)`` over the window. ``tau``: the fit's residual
    correlation time in samples (:func:`correlation_time`): cost differences count ``1/τ`` as much, as the
    data's information does in the reported covariance. ``carried``: the previous probe's minima within its
    quantile; each is refitted from its contacts at this window's first sample, so an ambiguity holds until
    the data decide it (the displacements along today's least certain directions need not reach it again)."""
    n, D = fitter.n, fitter.D
    weak = np.eye(D) * 1e-4
    wf = _Fitter(fitter.data, opt, fitter.s_ref, fitter.kappa_ref, weak, fitter.sigma**2)
    th0, _, tr0, _ = wf.fit(theta, idx, jacobian=False)  # only θ and the residual of the probe fits are used
    c0 = float(np.sum(tr0.residual**2)) / fitter.sigma**2
    # the χ²(2) quantile in units of the data's own residual variance where that exceeds σ² (noise-free data
    # leave a model error above the floor σ²: a cost difference far below it says nothing)
    dof = max(float(np.sum(fitter.data.mask[idx] > 0)) * 6 - D, 1.0)
    # and residuals correlated over τ samples carry the information of 1/τ as many (the covariance's rule)
    tol = float(chi2_ppf(0.95, 2)) * max(c0 / dof, 1.0) * max(tau, 1.0)
    # each finger's least certain tangent direction (its block of the fit's Gauss-Newton information)
    Hd = J.T @ J
    starts = []
    for i in range(n):
        if not np.any(fitter.data.mask[idx, i] > 0):
            continue
        e = np.linalg.eigh(Hd[2 * i : 2 * i + 2, 2 * i : 2 * i + 2])[1][:, 0]
        for a in opt.probe_angles:
            for sgn in (1.0, -1.0):
                t = th0.copy()
                t[2 * i : 2 * i + 2] += sgn * a * e
                starts.append(t)
    for old_idx, old_s, old_kap in carried or []:
        at = np.flatnonzero(old_idx == idx[0])
        t = fitter.coordinates(old_s[at[0]], old_kap) if at.size else None  # its contacts at this window's first sample
        if t is not None:
            starts.append(t)
    P_amb = np.zeros((D, D))
    best, best_c = None, c0 - tol
    widest: dict[int, int] = {}  # per finger, the start whose minimum within the tolerance is farthest from the fit
    found: dict[int, tuple] = {}  # those minima by start, each kept once however many fingers it sets
    for k, t in enumerate(starts):
        th, _, tr, _ = wf.fit(t, idx, jacobian=False)
        c = float(np.sum(tr.residual**2)) / fitter.sigma**2
        if c <= c0 + tol:
            d = th - theta
            for j in range(n):
                dj = d[2 * j : 2 * j + 2]
                blk = P_amb[2 * j : 2 * j + 2, 2 * j : 2 * j + 2]
                if dj @ dj > np.trace(blk):
                    P_amb[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = np.outer(dj, dj)
                    if dj @ dj > 1e-6:  # another minimum, not the fit's own refound
                        widest[j] = k
                        if k not in found:
                            found[k] = (idx, np.array(tr.s), np.clip(fitter.kappa_ref + th[2 * n :], 0.0, opt.max_curvature))
        if c < best_c:
            best, best_c = th, c
    # the minima that set the ambiguity, each once (at most one per finger: the next probe's extra fits)
    alts = [found[k] for k in sorted(set(widest.values()))]
    return P_amb, best, len(starts), alts


def _reacquire(fitter: _Fitter, theta: np.ndarray, base_res: np.ndarray, idx: np.ndarray, i: int, opt: WindowOptions, n_free: np.ndarray):
    """Refit the window ``idx`` (sample indices) with finger ``i`` taken as touching over its last
    ``opt.reacquire_every`` seconds and, if that is refused, over its last ``opt.presence_span`` seconds (a
    finger that touched since holds its approach in the longer span), each from the fit ``θ`` with what the
    arrival prior knew of finger ``i`` forgotten. Returns ``(fitter, θ, J, trajectory, solver result)`` of the
    first fit whose cost increase per degree of freedom of finger ``i`` there is within ``opt.presence_ratio``
    of the other fingers' cost per degree of freedom and in which the finger moves more than the noise
    explains, else None (and the data's mask as it was). ``base_res``: the residuals of the fit ``θ`` (finger
    ``i`` out); ``n_free`` per finger."""
    for span in sorted({opt.reacquire_every, opt.presence_span}, reverse=True):
        found = _reacquire_over(fitter, theta, base_res, idx, i, opt, n_free, span)
        if found is not None:
            return found
    return None


def _reacquire_over(fitter: _Fitter, theta: np.ndarray, base_res: np.ndarray, idx: np.ndarray, i: int, opt: WindowOptions,
                    n_free: np.ndarray, span: float):
    """:func:`_reacquire` over the window's last ``span`` seconds."""
    data, n = fitter.data, fitter.n
    recent = idx[data.t[idx] > data.t[idx[-1]] - span]
    others = np.flatnonzero(np.arange(n) != i)
    if recent.size < 2:
        return None
    saved = data.mask[recent, i].copy()
    data.mask[recent, i] = 1.0
    Lam = fitter.Lam.copy()
    b = slice(2 * i, 2 * i + 2)
    Lam[b, :] = 0.0
    Lam[:, b] = 0.0
    Lam[b, b] = np.eye(2) / opt.prior_std**2
    trial = _Fitter(data, opt, fitter.s_ref, fitter.kappa_ref, Lam, fitter.sigma**2)
    th, J, ro, lm = trial.fit(theta, idx)
    # the window-level joining statistic over the recent samples: the trial fit's cost (finger i in) less
    # the fit's (finger i out), per degree of freedom of finger i, against the others' cost per dof
    k = recent.size
    c_in = float(np.sum(ro.residual.reshape(idx.size, n, 6)[-k:] ** 2))
    c_out = float(np.sum(base_res.reshape(idx.size, n, 6)[-k:] ** 2))
    mk = data.mask[recent][:, others]
    dof_o = float(np.sum(mk * (6 - n_free[others]))) - 6.0 * k
    a_i = (c_in - c_out) / (k * (6 - int(n_free[i])))
    # the others' residual per dof, not below the noise level σ² (and σ² alone where they leave no dof); and a
    # motion the noise does not explain (as the pooled test's re-entry): a still finger fits any contact, which
    # says nothing (a part ρ of its own motion, as the pooled test asks, kept a finger flagged while another
    # dragged the fit out for most of a second on the paper scenario)
    scale = max(c_out / dof_o, fitter.sigma**2) if dof_o > 0 else fitter.sigma**2
    moving = float(np.sum(data.rd.z[recent, i] ** 2)) > fitter.sigma**2 * float(chi2_ppf(1.0 - opt.false_alarm, 6 * k))
    if moving and a_i <= opt.presence_ratio * scale:
        return trial, th, J, ro, lm
    data.mask[recent, i] = saved
    return None


def _advance_prior(prev, gs: int, grid: np.ndarray, opt: WindowOptions, nk: int):
    """Arrival prior at grid position ``gs`` from the last fit: the prior there plus the information of the
    samples that leave the window, carried forward by the kinematics, with process noise."""
    fitter, theta, J, ga, ge, tau, tr = prev
    n = fitter.n
    rows = (gs - ga) * n * 6
    Jd = J[:rows]
    P = _safe_inv(Jd.T @ Jd / tau + fitter.Lam)
    s_new, kap_new, T = fitter.transport(theta, tr, gs - ga)
    span = float(fitter.data.t[grid[gs]] - fitter.data.t[grid[ga]])
    q = np.r_[np.full(2 * n, opt.process_std**2 * span), np.full(nk, opt.curvature_process_std**2 * span)]
    Pn = T @ P @ T.T + np.diag(q)
    return s_new, kap_new, _safe_inv(Pn)
