"""Batch contact identification (paper eqs. 9–10) with an identifiability report.

From ``m`` samples of fingertip poses and twists, and fingertip surfaces with contact types, estimate the
contact of every finger (assumed fixed on the fingertip over the samples): contact point in tip and world
coordinates, outward normal, object twist and contact velocities, with covariances, a solver status and a
report of what the data do not determine. Conventions: ``docs/conventions.md``.

The solver is :func:`kincontact.solver.minimize` (Levenberg–Marquardt, normal-equation form) on the
variable-projection objective of :mod:`kincontact.measure` (object twists and contact velocities eliminated
per sample), stepping on the unit sphere of ray directions; its normal equations come from the compiled
:mod:`kincontact.kernels_identify`. Without an initial guess it starts from many points (the cold start):
the seeds of :func:`cold_start_seeds` are ranked by their cost on a subset of the samples, the best
distinct ones refined there, and only those that end near the best are refined on all samples.

The result carries two verdicts: ``status`` (:class:`kincontact.solver.Status`, why the solver stopped) and
``outcome`` (:class:`Outcome`, what the data say: identified, partly, not identifiable, or a model misfit).

What the result claims is tested against the noise:

* **goodness of fit**: the cost is compared with what the noise explains, ``σ₀² χ²(dof)``, ``dof`` the
  residual's degrees of freedom (constraints minus ``2n``). ``σ₀² = 1`` with a given twist covariance;
  without one, ``σ₀²`` is the white-noise variance of the whitened twists estimated from their
  high-frequency content (:func:`kincontact.noise.hf_noise_std`, which needs the samples to be a time
  series; on samples that are not, the estimate errs high and the test only loses power), carried to the
  residual per sample by the least-squares fit's residual-maker (so that a weighting that hides some
  components hides their noise too). A cost far
  above it (wrong scene units or rotations, contacts that roll or slip, a non-rigid object) is
  :attr:`Status.MODEL_MISFIT` and no contact is claimed identifiable;
* **covariance**: Gauss–Newton ``σ² (J^T J)^{-1}`` with ``σ²`` the fit's cost per degree of freedom, never
  below ``σ₀²`` (a given covariance that understates the noise is inflated; a fit to noise that nothing
  determines overfits, and its cost understates the noise). An estimated ``σ₀²`` more than
  ``misfit_ratio`` times the cost per degree of freedom is the signal leaking into the high frequencies
  (samples that are no time series), not noise, and is not used;
* **relative motion above the noise**: a contact is located by the relative motion at it, and ``J``'s
  columns of finger ``i`` are linear in that motion's fitted components ``w_i``. Fitted to noise alone
  they have an energy ``N_i`` of the order ``σ² k_i m`` (``k_i`` free components, ``m`` samples; computed
  exactly from the least-squares fit's covariance), which makes ``J^T J`` look informative when nothing
  is there (a rigid grasp with noise). With ``E_i`` the fitted energy, the information of finger ``i`` is
  therefore scaled by ``(E_i − N_i)/E_i`` (the columns by its square root), and is zero unless ``E_i``
  exceeds the noise's quantile (``motion_false_alarm``): then the contact is not identifiable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from functools import lru_cache

import numpy as np
from scipy.special import gammaincc, gammainccinv

from ._linalg import cross, inv_small
from ._validate import check_options
from .contact import ContactType, free_basis
from .errors import InputError
from .logs import FingertipLog
from .measure import RANK_RTOL, SHIFT_RTOL, Evaluation, Problem, evaluate, pinv_sym, retract
from .noise import hf_noise_std
from .scene import Scene
from .solver import STATUS_MESSAGES, LMOptions, LMResult, Status, minimize
from .surfaces import direction_from_params, fibonacci_directions, params_from_direction, tangent_basis

try:  # numba is a core dependency; without it the numpy reference (measure.evaluate) serves
    from .kernels import SURF_GIVEN, backend
    from .kernels_identify import (
        Prepared,
        contact_velocity_kernel,
        determined_kernel,
        fit_stats_kernel,
        hf_noise_kernel,
        normal_terms_kernel,
        prepare,
        retract_kernel,
        sample_sv_kernel,
    )
except ModuleNotFoundError as _exc:  # pragma: no cover - exercised only on installs without numba
    if _exc.name not in ("numba", "llvmlite"):
        raise
    SURF_GIVEN = 0
    backend = prepare = normal_terms_kernel = retract_kernel = fit_stats_kernel = contact_velocity_kernel = Prepared = None  # pyright: ignore[reportConstantRedefinition]
    determined_kernel = sample_sv_kernel = hf_noise_kernel = None  # pyright: ignore[reportConstantRedefinition]

_TINY = float(np.finfo(float).tiny)

__all__ = [
    "Outcome",
    "OUTCOME_MESSAGES",
    "IdentifyOptions",
    "Alternative",
    "IdentifiabilityReport",
    "IdentificationResult",
    "identify",
    "normal_terms",
    "cold_start_seeds",
]


class Outcome(str, Enum):
    """What the identification concludes from the data (the solver's own verdict is a :class:`kincontact.solver.Status`)."""

    IDENTIFIED = "identified"
    PARTLY_IDENTIFIED = "partly_identified"
    NOT_IDENTIFIABLE = "not_identifiable"
    MODEL_MISFIT = "model_misfit"


OUTCOME_MESSAGES = {
    Outcome.IDENTIFIED: "every contact is determined by the data",
    Outcome.PARTLY_IDENTIFIED: "some contacts are not determined by the data (see the identifiability report)",
    Outcome.NOT_IDENTIFIABLE: "the data do not determine the contacts (see the identifiability report)",
    Outcome.MODEL_MISFIT: (
        "the model does not fit the data: the cost is far above what the noise explains (scene units or "
        "rotations wrong, contacts rolling or slipping over the samples, or a non-rigid object?)"
    ),
}


@dataclass(frozen=True)
class IdentifyOptions:
    """Settings of :func:`identify`."""

    max_iter: int = 100
    """Maximum number of Levenberg–Marquardt iterations."""
    step_tol: float = 1e-12
    """Stop when the largest tangent step (rad of ray direction) is below this."""
    cost_tol: float = 1e-14
    """Stop when the relative cost decrease of an accepted step is below this."""
    grad_tol: float = 1e-14
    """Stop when the gradient norm relative to the data energy is below this."""
    zero_cost_rtol: float = 1e-26
    """Cost below this fraction of the data energy counts as an exact fit."""
    max_step: float = 0.4
    """Largest tangent step per finger and iteration (rad)."""
    n_seeds: int = 64
    """Number of starting points screened in a cold start (by their cost on the screening samples)."""
    n_screen: int = 12
    """Number of the best-ranked distinct seeds refined to convergence on the screening samples."""
    n_refine: int = 8
    """At most this many of those, the ones ending near the best screening cost, are refined on all samples."""
    screen_samples: int = 60
    """At most this many samples (evenly spread) are used to screen and refine the seeds of a cold start."""
    null_rtol: float = 1e-12
    """A direction is undetermined when its curvature ``λ`` of ``J^T J`` is below this fraction of the data energy."""
    max_point_std: float = 0.25
    """... or when the standard deviation of the contact point along it exceeds this fraction of the tip size."""
    alt_cost_factor: float = 9.0
    """A distinct minimum fits 'equally well' when its cost exceeds the best by less than this times the noise variance (per parameter) …"""
    alt_cost_rtol: float = 1e-16
    """… or, for noise-free data, by less than this fraction of the data energy."""
    alt_min_distance: float = 0.05
    """Minima whose contact points differ by less than this fraction of the tip size are the same solution."""
    seed: int = 0
    """Random seed of the cold start (the result is deterministic for a given seed)."""
    misfit_false_alarm: float = 1e-6
    """The model does not fit when the cost exceeds the noise's χ²(dof) quantile at this probability …"""
    misfit_ratio: float = 3.0
    """… and is more than this many times the noise's expectation (the noise scale is an approximation:
    an estimated one, or a covariance floored by :data:`kincontact.measure.COV_FLOOR`)."""
    motion_false_alarm: float = 1e-3
    """A finger's fitted relative motion counts as motion (not noise) above the noise's χ² quantile at this
    probability (module docstring)."""

    def __post_init__(self):  # every field checked by its type (kincontact._validate.check_options)
        check_options(
            self,
            nonnegative=("step_tol", "cost_tol", "grad_tol", "zero_cost_rtol", "null_rtol", "alt_cost_rtol", "alt_min_distance"),
            probability=("misfit_false_alarm", "motion_false_alarm"),
            from_zero=("seed", "n_refine"),
        )


@dataclass(frozen=True)
class Alternative:
    """Another set of contacts that fits the data (nearly) as well as the best."""

    u: np.ndarray  # (n, 2) rad
    contact_point_tip: np.ndarray  # (n, 3) m
    cost: float
    differs: np.ndarray  # (n,) bool: fingers whose contact differs from the best solution


@dataclass(frozen=True)
class IdentifiabilityReport:
    """What the data determine.

    ``singular_values (2n,)`` of the whitened residual's Jacobian with respect to the tangent steps, in
    decreasing order; ``undetermined`` the directions (columns of ``directions (2n, k)``) the data do not
    determine, and ``point_directions (k, n, 3)`` the corresponding motions of the contact points (tip
    coordinates, unit overall); ``alternatives`` other solutions that fit equally well; ``constraints_per_sample``
    the largest rank of a single sample's Jacobian (scalar constraints on the contacts per sample);
    ``total_rank`` the rank of the stacked Jacobian (``2n`` when everything is determined).
    """

    singular_values: np.ndarray
    directions: np.ndarray
    point_directions: np.ndarray
    alternatives: tuple[Alternative, ...]
    constraints_per_sample: int
    total_rank: int
    identifiable: np.ndarray
    notes: tuple[str, ...] = ()
    fit_ratio: float = float("nan")
    """The cost over what the noise explains (``σ₀² dof``; about 1 when the model fits); NaN when the noise is unknown."""
    noise_source: str = "unknown"
    """Where ``σ₀²`` comes from: ``"given"`` (the log's ``twist_cov``), ``"estimated"`` (the twists'
    high-frequency content), ``"unreliable"`` (that estimate is far above the cost per degree of freedom: the
    signal, not noise; the scale is the fit's own) or ``"unknown"`` (too few samples: the fit is not tested)."""
    motion_snr: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """``(n,)``: each finger's fitted relative-motion energy over what noise alone gives (1: no motion seen)."""


@dataclass(frozen=True)
class IdentificationResult:
    """Result of :func:`identify`. Arrays are indexed sample first, then finger.

    - ``u (n, 2)``: chart parameters (longitude, colatitude), rad; ``s (n, 3)`` ray directions (tip coords);
    - ``contact_point_tip (n, 3)`` m; ``contact_point_world (m, n, 3)`` m; ``normal_world (m, n, 3)``
      (outward tip normal);
    - ``object_lin_vel (m, 3)`` m/s, ``object_ang_vel (m, 3)`` rad/s: object twist, ``WORLD`` (velocity of
      the object point at the world origin);
    - ``contact_velocity (m, n, 6)``: the relative twist of object w.r.t. finger in the contact (Gauss)
      frame, (v, ω), ``LOCAL`` (the paper's ``v_c``; zero in the constrained components);
    - ``cost``: the weighted inconsistency (eq. 9's objective), dimensionless with a given covariance,
      (rad/s)² with the default weighting; ``noise_variance``: the variance scale ``σ²`` of the covariances
      (the cost per degree of freedom; with a given covariance at least 1);
    - ``u_cov (n, 2, 2)`` rad² (NaN at the apex, where the chart is singular), ``point_cov_tip (n, 3, 3)`` m²;
    - ``identifiable (n,)``; ``status`` (the solver's, :class:`kincontact.solver.Status`), ``outcome``
      (:class:`Outcome`), ``message``, ``iterations``; ``report``; ``trace`` (cost per iteration).
    """

    finger_names: tuple[str, ...]
    u: np.ndarray
    s: np.ndarray
    contact_point_tip: np.ndarray
    contact_point_world: np.ndarray
    normal_world: np.ndarray
    object_lin_vel: np.ndarray
    object_ang_vel: np.ndarray
    contact_velocity: np.ndarray
    cost: float
    noise_variance: float
    u_cov: np.ndarray
    point_cov_tip: np.ndarray
    identifiable: np.ndarray
    status: Status
    outcome: Outcome
    message: str
    iterations: int
    report: IdentifiabilityReport
    trace: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_arrays(self) -> dict:
        """The result as a dict of arrays (the ``RESULT.npz`` layout of ``kincontact identify``)."""
        alts = self.report.alternatives
        return {
            "finger_names": np.array(self.finger_names),
            "u": self.u,
            "s": self.s,
            "contact_point_tip": self.contact_point_tip,
            "contact_point_world": self.contact_point_world,
            "normal_world": self.normal_world,
            "object_lin_vel": self.object_lin_vel,
            "object_ang_vel": self.object_ang_vel,
            "contact_velocity": self.contact_velocity,
            "cost": np.array(self.cost),
            "noise_variance": np.array(self.noise_variance),
            "u_cov": self.u_cov,
            "point_cov_tip": self.point_cov_tip,
            "identifiable": self.identifiable,
            "status": np.array(self.status.value),
            "outcome": np.array(self.outcome.value),
            "message": np.array(self.message),
            "iterations": np.array(self.iterations),
            "singular_values": self.report.singular_values,
            "constraints_per_sample": np.array(self.report.constraints_per_sample),
            "total_rank": np.array(self.report.total_rank),
            "fit_ratio": np.array(self.report.fit_ratio),
            "motion_snr": self.report.motion_snr,
            "alternative_u": np.array([a.u for a in alts]) if alts else np.zeros((0, len(self.finger_names), 2)),
            "alternative_cost": np.array([a.cost for a in alts]),
            "trace": self.trace,
        }

    def summary(self) -> str:
        """A readable summary table."""
        lines = [
            f"outcome: {self.outcome.value}   solver: {self.status.value} after {self.iterations} iterations ({self.message})",
            f"cost: {self.cost:.3e} ({self.report.fit_ratio:.3g} × the noise's, noise {self.report.noise_source})   "
            f"samples: {self.contact_point_world.shape[0]}   "
            f"constraints/sample: {self.report.constraints_per_sample}   rank: {self.report.total_rank}/{2 * len(self.finger_names)}",
            f"{'finger':>16} {'lon[deg]':>9} {'colat[deg]':>10} {'x_tip[mm]':>9} "
            f"{'y_tip[mm]':>9} {'z_tip[mm]':>9} {'std[mm]':>8} identifiable",
        ]
        for i, name in enumerate(self.finger_names):
            p = self.contact_point_tip[i] * 1e3
            std = np.sqrt(max(np.trace(self.point_cov_tip[i]), 0.0)) * 1e3
            lines.append(
                f"{name:>16} {np.rad2deg(self.u[i, 0]):9.3f} {np.rad2deg(self.u[i, 1]):10.3f} "
                f"{p[0]:9.4f} {p[1]:9.4f} {p[2]:9.4f} {std:8.4f} {'yes' if self.identifiable[i] else 'NO'}"
            )
        for a in self.report.alternatives:
            which = ", ".join(n for n, d in zip(self.finger_names, a.differs) if d)
            lines.append(f"alternative solution (cost {a.cost:.3e}) differs at: {which}")
        lines.extend(f"note: {t}" for t in self.report.notes)
        return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# solver


def normal_terms(problem: Problem, s: np.ndarray, jacobian: bool = True, prepared=None):
    """Cost ``(G,)`` and, with ``jacobian``, ``J^T J (G, 2n, 2n)`` and ``J^T e (G, 2n)`` at ray directions ``s (G, n, 3)``
    (:func:`kincontact.measure.evaluate`'s, from the compiled :mod:`kincontact.kernels_identify` when selected and
    every surface is built in). ``prepared``: the problem's :func:`kincontact.kernels_identify.prepare` (computed if
    None)."""
    s = np.ascontiguousarray(s, dtype=float)
    if prepare is not None and backend is not None and backend() == "numba":
        P = prepared if prepared is not None else prepare(problem)
        if not P.given:
            out = normal_terms_kernel(*P.args(), s, jacobian, SHIFT_RTOL, False, RANK_RTOL)  # pyright: ignore[reportOptionalCall, reportCallIssue]
            return out[0], out[1], out[2]
    ev = evaluate(problem, s, jacobian=jacobian)
    return ev.cost, ev.JtJ, ev.Jte


def _final_evaluation(
    problem: Problem, s: np.ndarray, prepared=None, JtJ: np.ndarray | None = None
) -> tuple[Evaluation, np.ndarray, np.ndarray]:
    """:func:`kincontact.measure.evaluate` with ``exact_rank`` at one estimate ``s (n, 3)`` (the fields the result needs:
    cost, ``J^T J``, ``J^T e``, object twists, contact velocities, contact points and normals, ranks), the
    object-twist normal matrices' pseudo-inverses ``(m, 6, 6)`` and the contact velocities in the kernels' padded
    layout ``(m, n, 3)`` (zeros beyond each finger's free components); compiled (:mod:`kincontact.kernels_identify`) when
    selected and every surface is built in. ``JtJ (2n, 2n)``: the solver's at ``s``, if known: where every sample's
    object twist is determined (full rank) the rank-revealing step is the solver's up to the shift's round-off, so
    the derivatives are not recomputed (``Jte`` is then None)."""
    if prepare is not None and backend is not None and backend() == "numba":
        P = prepared if prepared is not None else prepare(problem)
        if not P.given:
            s1 = np.ascontiguousarray(s[None], dtype=float)
            out = normal_terms_kernel(*P.args(), s1, JtJ is None, SHIFT_RTOL, True, RANK_RTOL)  # pyright: ignore[reportOptionalCall, reportCallIssue]
            if JtJ is not None and not np.all(out[7] == 6):
                out = normal_terms_kernel(*P.args(), s1, True, SHIFT_RTOL, True, RANK_RTOL)  # pyright: ignore[reportOptionalCall, reportCallIssue]
                JtJ = None
            cost, JtJk, Jte, V, w, d, nw, rank, Hp, c_tip, dc_tip = out
            ws = [w[:, :, i, : ct.n_free] for i, ct in enumerate(problem.scene.contact_types)]
            ev = Evaluation(cost, None, V, ws, d, nw, c_tip, dc_tip, rank)  # pyright: ignore[reportArgumentType]  # no residual asked for
            ev.JtJ, ev.Jte = (JtJk, Jte) if JtJ is None else (np.asarray(JtJ)[None], None)
            return ev, Hp[0], w[0]
    ev = evaluate(problem, s[None], exact_rank=True)
    w = np.zeros((problem.m, problem.n, 3))
    for i, wi in enumerate(ev.w):
        w[:, i, : wi.shape[-1]] = wi[0]
    return ev, pinv_sym(ev.Hf[0].sum(axis=1))[0], w


@lru_cache(maxsize=32)
def _lm_options(options: IdentifyOptions, max_iter: int) -> LMOptions:
    """The solver settings of ``options`` for the cost ``½ L`` (gradient ``J^T e``) and the scale ``½ energy``."""
    return LMOptions(
        max_iter=max_iter,
        step_tol=options.step_tol,
        cost_tol=options.cost_tol,
        grad_tol=2.0 * options.grad_tol,
        zero_cost_rtol=options.zero_cost_rtol,
        max_step=options.max_step,
        model_tol=options.cost_tol,  # the last step of a converging fit changes the cost below cost_tol: not tried
    )


def _refine(problem: Problem, s0: np.ndarray, options: IdentifyOptions, prepared=None, max_iter: int | None = None) -> LMResult:
    """Levenberg–Marquardt (:func:`kincontact.solver.minimize`) from ray directions ``s0 (n, 3)``; the result's
    ``cost`` is ``½ L`` (the solver's convention)."""
    n = problem.n
    prep = prepared if prepared is not None or prepare is None else prepare(problem)
    compiled = retract_kernel is not None and backend is not None and backend() == "numba"
    args = prep.args() if compiled and prep is not None and not prep.given else None

    def fun(s):
        if args is not None:  # the kernel directly: the wrapper's per-call checks are a tenth of a small problem's time
            c, JtJ, Jte = normal_terms_kernel(*args, s[None], True, SHIFT_RTOL, False, RANK_RTOL)[:3]  # pyright: ignore[reportOptionalCall, reportCallIssue]
        else:
            c, JtJ, Jte = normal_terms(problem, s[None], True, prep)
        return 0.5 * c[0], Jte[0], JtJ[0]

    def step(s, d):
        if compiled:
            return retract_kernel(s, d)  # pyright: ignore[reportOptionalCall]
        return retract(s[None], d.reshape(1, n, 2))[0]

    opt = _lm_options(options, options.max_iter if max_iter is None else max_iter)
    return minimize(fun, s0, form="normal", retract=step, options=opt, scale=0.5 * max(problem.energy, _TINY), block=2)


def _candidate(res: LMResult):
    """``(s, L, status, iterations, trace of L, J^T J at s)`` of a solver result."""
    return (res.x, 2.0 * res.cost, res.status, res.iterations, 2.0 * res.costs, res.hessian)


def cold_start_seeds(problem: Problem, count: int, rng: np.random.Generator) -> np.ndarray:
    """Starting ray directions ``(count, n, 3)`` for a cold start.

    The first seed puts every contact at the tip point facing the centroid of the other fingertips (a
    grasp squeezes the object between the tips); the next vary one finger at a time over the tip; the
    rest are random combinations biased towards the facing side.
    """
    sc = problem.scene
    n = problem.n
    R = problem.R
    r = problem.r  # tip origins relative to centroid
    facing = np.empty((n, 3))
    for i, surf in enumerate(sc.surfaces):
        others = (r.sum(axis=1) - r[:, i]) / max(n - 1, 1) - r[:, i]  # centroid of the others minus this tip
        dirs_tip = np.einsum("mji,mj->mi", R[:, i], others)
        dmean = dirs_tip.mean(axis=0)
        if np.linalg.norm(dmean) < 1e-12:
            dmean = np.array([0.0, 0.0, 1.0])
        facing[i] = surf.support_direction(dmean / np.linalg.norm(dmean))
    fib = fibonacci_directions(24)
    seeds = [facing]
    for i in range(n):
        for f in fib[::2]:
            sd = facing.copy()
            sd[i] = f
            seeds.append(sd)
    while len(seeds) < count:
        sd = np.empty((n, 3))
        for i in range(n):
            v = rng.normal(size=3)
            v /= np.linalg.norm(v)
            if v @ facing[i] < 0 and rng.uniform() < 0.7:
                v = -v
            sd[i] = v
        seeds.append(sd)
    return np.array(seeds[:count])


def _symmetric_candidates(problem: Problem, s: np.ndarray) -> list[np.ndarray]:
    """Known alternative solutions of the model, to be refined and compared: the mirror of a contact along
    the line through two contacts (rolling with twist, two fingers), the antipodal normal (sliding)."""
    sc = problem.scene
    n = problem.n
    out = []
    mirror = n == 2 and all(ct is ContactType.ROLLING_TWIST for ct in sc.contact_types)
    if not mirror and ContactType.SLIDING not in sc.contact_types:
        return out
    c_tip = np.stack([sf.point(s[i]) for i, sf in enumerate(sc.surfaces)])
    if mirror:
        j = problem.m // 2
        R, r = problem.R[j], problem.r[j]
        cw = r + np.einsum("fij,fj->fi", R, c_tip)
        mirrored = []
        for i in range(2):
            k = 1 - i
            dirw = cw[i] - cw[k]
            dtip = R[i].T @ dirw / np.linalg.norm(dirw)
            # second intersection of the line c_i + t * dtip with tip i: search along t < 0
            mirrored.append(_line_second_hit(sc.surfaces[i], c_tip[i], dtip))
        for a in (0, 1):
            for b in (0, 1):
                if a == 0 and b == 0:
                    continue
                cand = s.copy()
                if a:
                    cand[0] = mirrored[0] / np.linalg.norm(mirrored[0])
                if b:
                    cand[1] = mirrored[1] / np.linalg.norm(mirrored[1])
                out.append(cand)
    for i, ct in enumerate(sc.contact_types):
        if ct is ContactType.SLIDING:
            cand = s.copy()
            nrm = sc.surfaces[i].normal(c_tip[i])
            cand[i] = sc.surfaces[i].support_direction(-nrm)
            out.append(cand)
    if sum(ct is ContactType.SLIDING for ct in sc.contact_types) > 1:
        cand = s.copy()
        for i, ct in enumerate(sc.contact_types):
            if ct is ContactType.SLIDING:
                cand[i] = sc.surfaces[i].support_direction(-sc.surfaces[i].normal(c_tip[i]))
        out.append(cand)
    return out


def _line_second_hit(surface, c, d):
    """The other point where the line ``c + t d`` (tip coordinates) crosses the surface."""
    ts = np.linspace(-4 * surface.size - 1e-9, -1e-6 * surface.size, 400)
    ph = surface.phi(c[None] + ts[:, None] * d[None])
    inside = ph < 0
    if not inside.any():
        return c
    k = int(np.argmax(inside))  # first inside sample from the far end
    lo, hi = ts[max(k - 1, 0)], ts[k]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if surface.phi(c + mid * d) < 0:
            hi = mid
        else:
            lo = mid
    return c + 0.5 * (lo + hi) * d


@lru_cache(maxsize=64)
def _spread_cached(m: int, k: int) -> tuple[int, ...]:
    return tuple(int(i) for i in np.unique(np.linspace(0, m - 1, min(m, k)).astype(int)))


def _spread(m: int, k: int) -> np.ndarray:
    """At most ``k`` sample indices spread evenly over ``m`` samples."""
    return np.array(_spread_cached(m, k))


def _u_jacobian(s: np.ndarray) -> np.ndarray:
    """``du/ds (n, 2, 3)`` of the chart (longitude, colatitude) at unit ``s``; NaN at the poles."""
    x, y, zc = s[..., 0], s[..., 1], s[..., 2]
    rxy2 = x**2 + y**2
    rxy = np.sqrt(rxy2)
    ok = rxy >= 1e-9
    r2, r1 = np.where(ok, rxy2, 1.0), np.where(ok, rxy, 1.0)  # no division by zero at the poles (NaN there below)
    out = np.empty(s.shape[:-1] + (2, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = -y / r2, x / r2, 0.0
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = zc * x / r1, zc * y / r1, -rxy
    out[~ok] = np.nan
    return out


def identify(
    log: FingertipLog,
    scene: Scene,
    u0: np.ndarray | None = None,
    options: IdentifyOptions | None = None,
) -> IdentificationResult:
    """Identify fixed contacts from a fingertip log (paper eq. 9) and derive points, normals, twists (eq. 10).

    The contacts must stay fixed on the fingertips over the samples (small test motions, the paper's
    section 3). Data from rolling contacts are fitted by fixed contacts elsewhere; when the noise is known
    (``twist_cov``) or can be estimated (a time series) and the bias shows above it, the result is
    :attr:`Status.MODEL_MISFIT`, otherwise it is a biased point (at 1e-3 rad joint noise the paper
    scenario's first 300 samples give index and middle "identifiable" 11 mm off): for rolling contacts use
    :func:`kincontact.observe` or :func:`kincontact.estimate_window`.

    ``log``: fingertip poses and ``LOCAL_WORLD_ALIGNED`` twists, fingers in the scene's order (see
    :func:`kincontact.io.match_scene`); ``twist_cov`` if present weighs the samples (otherwise
    ``diag(L² I, I)``, ``docs/conventions.md``). ``u0 (n, 2)``: optional initial chart parameters (rad);
    without it a cold start is made. Returns an :class:`IdentificationResult`.
    """
    options = options or _DEFAULTS
    if not isinstance(log, FingertipLog):
        raise InputError(f"identify: expected a FingertipLog, got {type(log).__name__}")
    problem = Problem.from_log(log, scene)
    n = scene.n
    prep = prepare(problem) if prepare is not None else None
    candidates = []
    if u0 is not None:
        u0 = np.asarray(u0, dtype=float)
        if u0.shape != (n, 2) or not np.all(np.isfinite(u0)):
            raise InputError(f"u0: expected finite (n, 2) = ({n}, 2) chart parameters in rad, got {u0.shape}")
        start = direction_from_params(u0)
        candidates.append(_candidate(_refine(problem, start, options, prep)))
        cold = False
    else:
        cold = True
        candidates, start = _cold_start(problem, scene, options, np.random.default_rng(options.seed), prep)
    best = _best(candidates, start)
    # known symmetric alternatives, refined
    sym = _symmetric_candidates(problem, best[0])
    for cand in sym:
        candidates.append(_candidate(_refine(problem, cand, options, prep)))
    best = _best(candidates, start)
    return _finish(problem, log, best, candidates, options, cold, prep)


_HF_ORDERS = np.array([2, 3, 4])  # noise.hf_noise_std's difference orders
_DEFAULTS = IdentifyOptions()  # immutable: checked once, not at every call


def _best(candidates: list, start: np.ndarray):
    """The candidate of least cost. Costs equal to round-off (within 1e-12 of each other, relative: mirror images that
    fit equally well, e.g. a sliding contact and its antipode) are not told apart by round-off but by the start
    ``s (n, 3)`` (``u0``, or the cold start's facing guess): the candidate whose directions are nearest to it. The
    others are reported as alternatives either way."""
    lo = min(c[1] for c in candidates)
    ties = [c for c in candidates if c[1] <= lo + 1e-12 * abs(lo)]
    return max(ties, key=lambda c: float(np.sum(c[0] * start)))


def _cold_start(problem: Problem, scene: Scene, options: IdentifyOptions, rng: np.random.Generator, prep) -> tuple[list, np.ndarray]:
    """Candidates ``(s, L, status, iterations, trace, JᵀJ)`` of a cold start: the seeds ranked by their cost on the
    screening samples, the ``n_screen`` best distinct ones refined there, and those ending within a few times
    the best screening cost (what the noise spreads; at most ``n_refine``) refined on all samples; and the first
    seed (the facing guess, :func:`_best`'s reference)."""
    seeds = cold_start_seeds(problem, options.n_seeds, rng)
    screen, sprep = problem, prep
    if problem.m > options.screen_samples:
        screen = problem.subset(np.linspace(0, problem.m - 1, options.screen_samples).astype(int))
        sprep = prepare(screen) if prepare is not None else None
    c0 = normal_terms(screen, seeds, False, sprep)[0]
    order = np.argsort(c0)
    picked = _distinct(seeds[order], scene, options.alt_min_distance, options.n_screen)
    fits = [_refine(screen, seeds[order][g], options, sprep) for g in picked]
    if screen is problem:
        return [_candidate(f) for f in fits], seeds[0]
    costs = np.array([f.cost for f in fits])
    order = np.argsort(costs)
    distinct = _distinct(np.array([fits[g].x for g in order]), scene, options.alt_min_distance, len(fits))
    near = 3.0 * costs[order[0]] + options.alt_cost_rtol * screen.energy
    keep = [order[g] for g in distinct if costs[order[g]] <= near][: max(options.n_refine, 1)]
    return [_candidate(_refine(problem, fits[g].x, options, prep)) for g in keep], seeds[0]


def _distinct(s_sorted: np.ndarray, scene: Scene, min_dist: float, k: int) -> list[int]:
    chosen: list[int] = []
    pts = np.stack([np.stack([sf.point(s_sorted[:, i]) for i, sf in enumerate(scene.surfaces)], axis=1)])[0]
    sizes = np.array([sf.size for sf in scene.surfaces])
    for g in range(len(s_sorted)):
        if all(np.any(np.linalg.norm(pts[g] - pts[c], axis=-1) > min_dist * sizes) for c in chosen):
            chosen.append(g)
        if len(chosen) >= k:
            break
    return chosen


def _finish(problem: Problem, log: FingertipLog, best, candidates, options: IdentifyOptions, cold: bool, prep=None) -> IdentificationResult:
    sc = problem.scene
    n, m = problem.n, problem.m
    s, cost, status, iters, trace, JtJ_s = best
    ev, Hp, wpad = _final_evaluation(problem, s, prep, JtJ_s)
    JtJ = ev.JtJ[0]
    energy = max(problem.energy, _TINY)
    resid_dim = int((6 * n - sum(ct.n_free for ct in sc.contact_types)) * m - int(np.sum(ev.rank[0])))
    dof = max(resid_dim - 2 * n, 1)
    known = log.twist_cov is not None
    ops = _fit_operators(problem, ev, Hp, hat=not known, prepared=prep, w=wpad)
    # what the noise explains: sigma0^2 dof (given covariance: sigma0^2 = 1; otherwise the residual-maker
    # I - X (X^T X)^+ X^T applied to the twists' high-frequency variances, per sample, over the s-fit's dof)
    if known:
        sigma0_2, noise_src = 1.0, "given"
    else:
        var = _twist_noise_variances(problem)
        if var is None:
            sigma0_2, noise_src = float("nan"), "unknown"
        else:
            expected = float(np.sum((1.0 - ops[0]) * var[None]))
            sigma0_2, noise_src = expected / max(resid_dim, 1), "estimated"
    fit_ratio = float(cost) / (sigma0_2 * dof) if np.isfinite(sigma0_2) else float("nan")
    misfit = bool(
        np.isfinite(sigma0_2)
        and fit_ratio > options.misfit_ratio
        and gammaincc(0.5 * dof, 0.5 * float(cost) / sigma0_2) < options.misfit_false_alarm  # chi2(dof).sf, without scipy.stats' overhead
    )
    # the covariances' scale: the fit's cost per degree of freedom, at least the noise's (a fit to noise that
    # nothing determines overfits); an estimated noise far above the cost is the signal leaking into the
    # high frequencies (samples that are no time series), not noise
    fit_s2 = float(cost) / dof
    if not known and np.isfinite(sigma0_2) and sigma0_2 > options.misfit_ratio * fit_s2:
        noise_src = "unreliable"
    sigma2 = max(fit_s2, sigma0_2) if noise_src in ("given", "estimated") else fit_s2
    # information of each finger scaled by the part of its fitted relative motion the noise does not explain
    snr, keep = _motion_above_noise(problem, ev, ops, sigma2, options.motion_false_alarm)
    Dk = np.repeat(np.sqrt(keep), 2)
    JtJ = JtJ * Dk[:, None] * Dk[None, :]
    lam, Q = np.linalg.eigh(JtJ)
    lam, Q = lam[::-1], Q[:, ::-1]
    sv = np.sqrt(np.maximum(lam, 0.0))
    sizes = np.array([sf.size for sf in sc.surfaces])
    dc = ev.dc_tip[0]  # (n, 3, 2)
    ident, point_dirs, point_cov, u_cov = _determined(Q, lam, sigma2, dc, sizes, options.null_rtol * energy, options.max_point_std, s, prep)
    # alternatives
    alts = []
    noisy = known or cost > 10 * options.zero_cost_rtol * energy  # sigma2 is 1 with a given covariance
    tol = max(options.alt_cost_factor * 2 * n * sigma2 if noisy else 0.0, options.alt_cost_rtol * energy)
    best_pts = ev.c_tip[0]
    seen = [best_pts]
    for cand in sorted(candidates, key=lambda c: c[1]):
        if cand is best or cand[1] - cost > tol:  # the best itself is seen already
            continue
        pts = np.stack([sf.point(cand[0][i]) for i, sf in enumerate(sc.surfaces)])
        if any(np.all(np.linalg.norm(pts - q, axis=-1) <= options.alt_min_distance * sizes) for q in seen):
            continue
        seen.append(pts)
        differs = np.linalg.norm(pts - best_pts, axis=-1) > options.alt_min_distance * sizes
        alts.append(Alternative(params_from_direction(cand[0]), pts, float(cand[1]), differs))
        ident &= ~differs
    for i in range(n):
        if not ident[i]:
            point_cov[i] = np.full((3, 3), np.inf)
            u_cov[i] = np.full((2, 2), np.inf)
    # per-sample constraint count and total rank
    tol_sv = 1e-7 * max(float(np.sqrt(energy / m)), 1e-300)
    cps = _sample_singular_values(problem, ev, Hp, wpad, s, _spread(m, 16), prep, tol_sv)[1]  # a sample of samples suffices
    total_rank = int(np.sum(lam > options.null_rtol * energy))
    notes = []
    outcome = Outcome.IDENTIFIED
    for i in (i for i in range(n) if keep[i] == 0.0):
        notes.append(f"{sc.finger_names[i]}: no relative motion above the noise at this contact")
    if misfit:
        ident[:] = False
        point_cov[:] = np.inf
        u_cov[:] = np.inf
        outcome = Outcome.MODEL_MISFIT
        notes.append(f"model does not fit: the cost is {fit_ratio:.3g} times what the noise ({noise_src}) explains")
    elif not ident.all():
        outcome = Outcome.PARTLY_IDENTIFIED if ident.any() else Outcome.NOT_IDENTIFIABLE
        bad = [sc.finger_names[i] for i in range(n) if not ident[i]]
        notes.append(f"not determined by these data: {', '.join(bad)}")
    if total_rank == 0:
        notes.append("no contact direction is determined (e.g. no relative motion at the contacts, or sliding with fewer than 4 fingers)")
    # outputs of eq. 10
    c_tip = ev.c_tip[0]
    cw = log.tip_pos + ev.d[0]  # d = R c_tip, the evaluation's contact points relative to the tip origins
    nw = ev.normal[0]
    V = ev.V[0]  # at centroid
    wo = V[:, 3:]
    vo = V[:, :3] - cross(wo, problem.centroid)  # velocity of the point at the world origin
    cvel = _contact_velocities(problem, ev, s, wpad, prep)
    return IdentificationResult(
        finger_names=sc.finger_names,
        u=params_from_direction(s),
        s=s,
        contact_point_tip=c_tip,
        contact_point_world=cw,
        normal_world=nw,
        object_lin_vel=vo,
        object_ang_vel=wo,
        contact_velocity=cvel,
        cost=float(cost),
        noise_variance=sigma2,
        u_cov=u_cov,
        point_cov_tip=point_cov,
        identifiable=ident,
        status=status,
        outcome=outcome,
        message=f"{OUTCOME_MESSAGES[outcome]}; {STATUS_MESSAGES[status]}" + (" (cold start)" if cold else ""),
        iterations=int(iters),
        report=IdentifiabilityReport(
            sv, Q, point_dirs, tuple(alts), cps, total_rank, ident, tuple(notes), fit_ratio, noise_src, snr
        ),
        trace=np.asarray(trace),
    )


def _compiled(prepared) -> bool:
    """Whether the compiled post-processing serves: numba selected and every surface built in (``prepared``: the
    problem's :class:`kincontact.kernels_identify.Prepared`, None without numba)."""
    return prepared is not None and backend is not None and backend() == "numba" and not prepared.given


def _determined(
    Q: np.ndarray, lam: np.ndarray, sigma2: float, dc: np.ndarray, sizes: np.ndarray, null_thr: float, max_std: float, s: np.ndarray,
    prepared=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the information ``Q diag(lam) Qᵀ`` (``lam (2n,)`` decreasing, ``Q (2n, 2n)`` its eigenvectors) determines
    about the contacts, at ray directions ``s (n, 3)`` with the points' derivatives along the tangent steps
    ``dc (n, 3, 2)`` and the variance scale ``sigma2``: a direction is undetermined when its curvature is at most
    ``null_thr`` or, with noise, the standard deviation of a contact point along it exceeds ``max_std`` times the
    tip's size (``sizes (n,)``); a contact is identifiable unless an undetermined direction moves it. Returns
    ``(identifiable (n,), the undetermined directions' point motions (k, n, 3)`` (unit each), ``point covariances
    (n, 3, 3)`` m², ``chart covariances (n, 2, 2)`` rad² (NaN at the poles)) from the pseudo-inverse over the
    determined directions. Compiled (:func:`kincontact.kernels_identify.determined_kernel`) unless
    ``KINCONTACT_KERNELS=numpy`` selects this numpy code."""
    n = s.shape[0]
    if determined_kernel is not None and _compiled(prepared):
        f = np.ascontiguousarray
        _, ident, point_dirs, point_cov, u_cov = determined_kernel(
            f(Q), f(lam), float(sigma2), f(dc, dtype=float), f(sizes, dtype=float), float(null_thr), float(max_std), f(s, dtype=float)
        )
        return ident, point_dirs, point_cov, u_cov
    # undetermined directions: tiny curvature, or (with noise) a point standard deviation above the bound
    pmove = np.matmul(dc, Q.reshape(n, 2, 2 * n)).transpose(2, 0, 1)  # point motion (2n, n, 3) per unit step along each direction
    pos = lam > 0
    std = np.where(pos[:, None], np.sqrt(sigma2 / np.where(pos, lam, 1.0))[:, None] * np.linalg.norm(pmove, axis=-1), np.inf)
    undet = (lam <= null_thr) | np.any(std > max_std * sizes, axis=1)
    ident = np.ones(n, dtype=bool)
    point_dirs = []
    for k in np.flatnonzero(undet):
        vec = Q[:, k].reshape(n, 2)
        w = np.sum(vec**2, axis=-1)
        ident &= ~(w > 0.05)
        point_dirs.append(pmove[k] / max(np.linalg.norm(pmove[k]), 1e-300))
    # covariance of the tangent steps (pseudo-inverse over determined directions)
    Qd = Q[:, ~undet]
    Cd = (Qd * (sigma2 / lam[~undet])) @ Qd.T
    return ident, np.array(point_dirs).reshape(-1, n, 3), *_covariances(s, dc, Cd)


def _covariances(s: np.ndarray, dc: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The contact points' covariances ``(n, 3, 3)`` (m², tip coordinates) and the chart parameters' ``(n, 2, 2)`` (rad²;
    NaN at the poles) from ``C (2n, 2n)``, the tangent steps' (its diagonal 2x2 blocks), at ray directions ``s (n, 3)``
    with the points' derivatives along the steps ``dc (n, 3, 2)`` (the numpy code of :func:`_determined`)."""
    n = s.shape[0]
    point_cov = np.zeros((n, 3, 3))
    u_cov = np.zeros((n, 2, 2))
    E = tangent_basis(s)  # (n, 3, 2) tangent basis used by the steps
    du = _u_jacobian(s)  # (n, 2, 3)
    for i in range(n):
        Ci = C[2 * i : 2 * i + 2, 2 * i : 2 * i + 2]
        point_cov[i] = dc[i] @ Ci @ dc[i].T
        Ju = du[i] @ E[i]
        u_cov[i] = Ju @ Ci @ Ju.T
    return point_cov, u_cov


def _sample_singular_values(
    problem: Problem, ev: Evaluation, Hp: np.ndarray, w: np.ndarray, s: np.ndarray, pick: np.ndarray, prepared=None, tol: float = -1.0
) -> tuple[np.ndarray, int]:
    """Singular values ``(k, 2n)`` (decreasing) of the whitened residual's Jacobian of each sample ``pick (k,)`` alone at
    ray directions ``s (n, 3)`` (:func:`kincontact.measure.evaluate`'s ``J``; ``ev``, ``Hp``, ``w``: :func:`_final_evaluation`'s
    at ``s``), and the largest number of them above ``tol`` in a sample (the constraints per sample). Compiled
    (:func:`kincontact.kernels_identify.sample_sv_kernel`: from the final evaluation, no new evaluation) unless
    ``KINCONTACT_KERNELS=numpy`` selects this numpy code or a surface is not built in. Both take the rank-revealing
    object-twist step (``exact_rank``). With a ``tol`` ≥ 0 the compiled code stops at the first sample with as many
    singular values above it as any sample can have (``2n``, or the residual's dimension ``6n − Σk − rank(H)``), and
    the rows of the samples not done are zeros: the largest count is the same."""
    n = problem.n
    if sample_sv_kernel is not None and _compiled(prepared):
        P = prepared
        f = np.ascontiguousarray
        ks = sum(ct.n_free for ct in problem.scene.contact_types)
        bound = min(2 * n, 6 * n - ks - int(np.min(ev.rank[0][pick]))) if tol >= 0 else 2 * n + 1  # pyright: ignore[reportOptionalSubscript]
        sv, _, most = sample_sv_kernel(P.R, P.r, P.cd, P.Cf, P.Wi, P.mask, P.ctype, P.skind, P.spar, P.diag,  # pyright: ignore[reportOptionalMemberAccess]
                                       f(s, dtype=float), f(ev.d[0]), f(ev.normal[0]), w, f(Hp), f(pick, dtype=np.int64), float(tol), bound)
        return sv, int(most)
    # the rank-revealing object-twist step, as the final evaluation's: the shifted one leaves the shift's round-off in
    # the derivatives where the step is rank-deficient (two fingers rolling with twist), above the rank test's tolerance
    per = evaluate(problem.subset(pick), s[None], full_jacobian=True, exact_rank=True).J[0].reshape(len(pick), 6 * n, 2 * n)  # pyright: ignore[reportOptionalMemberAccess]
    sv = np.linalg.svd(per, compute_uv=False)
    return sv, int(np.max(np.sum(sv > tol, axis=-1)))


def _twist_noise_variances(problem: Problem) -> np.ndarray | None:
    """White-noise variances ``(n, 6)`` of the whitened twist components from their high-frequency content
    (:func:`kincontact.noise.hf_noise_std`; compiled, :func:`kincontact.kernels_identify.hf_noise_kernel`, unless
    ``KINCONTACT_KERNELS=numpy`` selects the numpy code); None with too few samples. Floored at 1e-12 of the mean
    whitened energy per component (round-off)."""
    m, n = problem.m, problem.n
    if m < 12:
        est = np.full(6 * n, np.nan)
    elif hf_noise_kernel is not None and backend is not None and backend() == "numba":
        est = hf_noise_kernel(np.ascontiguousarray(problem.z.reshape(m, -1), dtype=float), _HF_ORDERS)
    else:
        est = hf_noise_std(problem.z.reshape(m, -1))
    if not np.any(np.isfinite(est)):
        return None
    floor = max(1e-12 * problem.energy / max(problem.z.size, 1), _TINY)
    var = np.where(np.isfinite(est), est**2, np.nanmean(est**2))
    return np.maximum(var, floor).reshape(n, 6)


def _fit_operators(problem: Problem, ev: Evaluation, Hp: np.ndarray, hat: bool = True, prepared=None, w: np.ndarray | None = None):
    """Per sample, of the least-squares fit of object twist and contact velocities together (whitened design
    ``X = [A | B_1 … B_n]``): the diagonal of the hat matrix ``X (XᵀX)⁺ Xᵀ`` ``(m, n, 6)``, per finger
    ``Σ_samples tr(B_i C_ii B_iᵀ)`` ``(n,)`` (``C_ii`` the contact-velocity block of ``(XᵀX)⁺``), and the whitened
    fitted energies (below); ``Hp (m, 6, 6)``: the pseudo-inverses ``H⁺`` of the object-twist normal matrices.

    By the Schur complement on the contact velocities (``M_i = B_iᵀB_i`` invertible, ``P_i = I − B_i M_i⁻¹ B_iᵀ``,
    ``H = Σ A_iᵀ P_i A_i``): the hat matrix is ``blockdiag(I − P_i) + (P A) H⁺ (P A)ᵀ`` and
    ``tr(B_i C_ii B_iᵀ) = k_i + tr(Q_i H⁺ Q_iᵀ)`` with ``Q_i = (I − P_i) A_i`` — 6×6 products per sample instead of a
    pseudo-inverse of the ``(6 + Σk) ×`` square ``XᵀX``. With a rank-deficient ``H`` (two fingers rolling with
    twist) ``H⁺`` makes this one generalised inverse of ``XᵀX``; the hat matrix does not depend on the choice.
    Also the fitted energies ``Σ_samples |B_i w_i|²`` ``(n,)``. Without ``hat`` (a given covariance needs no
    noise estimate) the hat diagonal is not computed (zeros). Compiled (:func:`kincontact.kernels_identify.fit_stats_kernel`,
    from the problem's ``prepared`` products, computed if None, and ``w (m, n, 3)`` the contact velocities padded as
    :func:`_final_evaluation` returns them, gathered from ``ev`` if None) unless ``KINCONTACT_KERNELS=numpy`` selects this numpy code."""
    m, n = problem.m, problem.n
    A, W = problem.A, problem.W
    if fit_stats_kernel is not None and prepare is not None and backend is not None and backend() == "numba":
        f = np.ascontiguousarray
        P = prepared if prepared is not None else prepare(problem)
        w = _padded(ev, m, n) if w is None else w
        return fit_stats_kernel(P.r, P.cd, P.Cf, P.Wi, P.Wf, f(ev.d[0]), f(ev.normal[0]), P.ctype, f(Hp), w, hat, P.diag)  # pyright: ignore[reportOptionalCall]
    hd = np.zeros((m, n, 6))
    noise_tr = np.empty(n)
    energy = np.empty(n)
    for i, ct in enumerate(problem.scene.contact_types):
        Bi = W[:, i] @ free_basis(ct, ev.d[0, :, i], ev.normal[0, :, i])  # (m, 6, k)
        Ri = Bi @ inv_small(np.swapaxes(Bi, -1, -2) @ Bi) @ np.swapaxes(Bi, -1, -2)  # I - P_i, the range of B_i
        Qi = Ri @ A[:, i]
        PAi = A[:, i] - Qi
        if hat:
            hd[:, i] = np.einsum("maa->ma", Ri) + np.sum((PAi @ Hp) * PAi, axis=-1)
        noise_tr[i] = ct.n_free * m + float(np.sum((Qi @ Hp) * Qi))
        energy[i] = float(np.sum(np.einsum("mij,mj->mi", Bi, ev.w[i][0]) ** 2))
    return hd, noise_tr, energy


def _motion_above_noise(problem: Problem, ev: Evaluation, ops, sigma2: float, false_alarm: float) -> tuple[np.ndarray, np.ndarray]:
    """Per finger: the whitened energy ``E_i`` of the fitted relative motion over its expectation ``N_i``
    under noise alone, and the factor ``(E_i − N_i)/E_i`` on the finger's information (0 when ``E_i`` is
    below the noise's quantile at ``false_alarm``, a χ²(k_i m) scaled to the mean ``N_i``).

    ``N_i = σ² Σ_j tr(B_ij C_ij B_ijᵀ)``: per sample the fitted ``B_i w_i`` is linear in the whitened
    twists, ``C`` the covariance (over ``σ²``) of the least-squares fit of object twist and contact
    velocities together (the object twist's error leaks into every finger's fitted motion; :func:`_fit_operators`)."""
    _, noise_tr, energies = ops
    m, n = problem.m, problem.n
    snr = np.zeros(n)
    keep = np.zeros(n)
    quantile = _chi2_quantiles(tuple(ct.n_free * m for ct in problem.scene.contact_types), false_alarm)
    for i in range(n):
        energy = float(energies[i])
        noise = sigma2 * float(noise_tr[i])
        snr[i] = energy / max(noise, _TINY)
        if noise <= 0 or energy > quantile[i] * noise:
            keep[i] = max(energy - noise, 0.0) / max(energy, _TINY)
    return snr, keep


def _padded(ev: Evaluation, m: int, n: int) -> np.ndarray:
    """The evaluation's contact velocities in the kernels' padded layout ``(m, n, 3)``."""
    w = np.zeros((m, n, 3))
    for i, wi in enumerate(ev.w):
        w[:, i, : wi.shape[-1]] = wi[0]
    return w


def _gauss_frames(scene: Scene, s: np.ndarray, which) -> np.ndarray:
    """The Gauss frames ``(n, 3, 3)`` (tip coordinates) of the fingers ``which`` at ray directions ``s (n, 3)``, the
    identity elsewhere and at the apex, where the frame is undefined: one call per distinct surface (numpy's per-call
    overhead, not the work, is the cost)."""
    n = s.shape[0]
    u = params_from_direction(s)
    F = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    todo = [i for i in which if np.hypot(s[i, 0], s[i, 1]) > 1e-9]
    while todo:
        idx = [i for i in todo if scene.surfaces[i] is scene.surfaces[todo[0]]]
        F[idx] = scene.surfaces[todo[0]].gauss_frame(u[idx])
        todo = [i for i in todo if i not in idx]
    return F


@lru_cache(maxsize=64)
def _chi2_quantiles(ks: tuple[int, ...], false_alarm: float) -> np.ndarray:
    """``chi2(k).isf(false_alarm) / k`` for each ``k`` of ``ks`` (one ufunc call, once per sample count and contact types)."""
    k = np.array(ks, dtype=float)
    out = 2.0 * gammainccinv(0.5 * k, false_alarm) / k
    out.flags.writeable = False
    return out


def _contact_velocities(problem: Problem, ev: Evaluation, s: np.ndarray, w: np.ndarray | None = None, prepared=None) -> np.ndarray:
    """Relative twist object − finger in each contact (Gauss) frame, ``LOCAL`` (v, ω), ``(m, n, 6)``. Compiled
    (:func:`kincontact.kernels_identify.contact_velocity_kernel`, which computes the built-in surfaces' frames; ``w``:
    the contact velocities padded as :func:`_final_evaluation` returns them, gathered from ``ev`` if None) unless
    ``KINCONTACT_KERNELS=numpy`` selects this numpy code."""
    sc = problem.scene
    m, n = problem.m, problem.n
    if contact_velocity_kernel is not None and backend is not None and backend() == "numba":
        P = prepared if prepared is not None else prepare(problem)  # pyright: ignore[reportOptionalCall]
        given = [i for i in range(n) if P.skind[i] == SURF_GIVEN]
        F = _gauss_frames(sc, s, given) if given else np.zeros((n, 3, 3))  # the kernel computes the built-in surfaces' frames
        f = np.ascontiguousarray
        w = _padded(ev, m, n) if w is None else w
        return contact_velocity_kernel(P.R, f(ev.d[0]), f(ev.normal[0]), P.ctype, w, f(s, dtype=float), P.skind, P.spar, F)
    F = _gauss_frames(sc, s, range(n))
    rel = np.empty((m, n, 6))
    for ct, idx in problem.groups:
        Psi = free_basis(ct, ev.d[0][:, idx], ev.normal[0][:, idx])  # (m, g, 6, k)
        w = np.stack([ev.w[i][0] for i in idx], axis=1)
        # the model is z = A V + B w, i.e. tip twist = X V_o + Psi w: object - tip = -Psi w (tip origin, LWA)
        rel[:, idx] = -np.einsum("mgik,mgk->mgi", Psi, w)
    rel[..., :3] += cross(rel[..., 3:], ev.d[0])  # velocity at the contact point
    # into the contact frame R F: (R F)^T x = F^T (R^T x), per twist part
    out = np.empty((m, n, 6))
    for h in (slice(0, 3), slice(3, 6)):
        out[..., h] = np.einsum("fji,mfj->mfi", F, np.einsum("mfji,mfj->mfi", problem.R, rel[..., h]))
    return out
