"""Cold start of the tracking estimators: find the contacts at the first sample of a log without a guess.

A batch identification that assumes the contacts fixed (:func:`kincontact.identify`) is the wrong model
once they roll: under nearly pure rolling the relative rotation axis lies almost in the tangent plane
through the contact, a contact displaced along that axis leaves a sample's inconsistency unchanged to first
order, and the little the samples say about that direction (the axis turning) is swamped by the bias of
the contacts' own motion: on the paper scenario the fixed-contact answer is 10 mm off even from the first
ten noise-free samples. The information is in the sequence of axes tied together by the contact
kinematics, so the start fits that model:

* **unknowns** ``θ``: the contacts at the window's first sample (two tangent coordinates of each ray
  direction, rad) and one object curvature at the contacts (1/m, between 0 and ``max_curvature``; no
  prior: the data determine it, or the covariance says they do not);
* **trajectory**: from ``θ`` the contacts are carried through the window by Montana's contact equations
  (:func:`kincontact.contact.rolling_rates`) driven by the relative twist each sample's object-twist fit
  gives (Adams–Bashforth 2), as the moving-horizon estimator does;
* **cost**: the sum of the samples' whitened inconsistencies (:func:`kincontact.measure.evaluate`);
* **starts**: the fixed-contact identification of the window and of its first quarter, the tip points
  facing the other tips, and the best-scoring of many seeds (:func:`kincontact.identify.cold_start_seeds`),
  each refined by Levenberg–Marquardt with the exact Jacobian that the window estimator's rollout carries
  (:mod:`kincontact.rollout`: forward sensitivities, compiled); the lowest cost wins.

The window grows (doubling, up to ``max_growth`` times the first; longer windows fitted on every k-th
sample) while some contact is not determined by it: a grasp that turns about one axis leaves the contacts'
positions along that axis unseen (the paper scenario's first 7.5 s segment turns about x: over it the
thumb's x position has a relative Gauss–Newton eigenvalue of 1e-11 even without noise; 10 s pin every
contact). The start then uses samples past the estimators' first outputs: estimates before the window's
end are not causal (``info["window"]`` says how many samples were used).

The initial covariance is the fit's own: Gauss–Newton ``σ² (J^T J)^{-1}`` of the tangent coordinates
(curvature marginalised), ``σ²`` the cost per degree of freedom, at least ``(min_relative_std · RMS whitened
twist)²`` (noise-free data leave the kinematics' discretisation error, which is not white and must not make
a direction look pinned) and, with a given twist covariance, at least 1. A direction the window does not
determine (a point standard deviation above ``max_point_std`` of the tip size, or a standard deviation
above the caller's ``prior_std``) gets the standard deviation ``undetermined_std`` instead, and so does a
finger whose contact another start's fit puts elsewhere at a cost within what the noise explains (a second
minimum). An undetermined finger starts at the tip point facing the other tips (a grasp squeezes the
object between them) with that large standard deviation. Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ._linalg import chi2_ppf
from ._validate import check_options
from .errors import InputError
from .identify import IdentifyOptions, cold_start_seeds, identify
from .logs import FingertipLog
from .measure import Problem, retract
from .rollout import RolloutData, rollout
from .scene import Scene
from .surfaces import direction_from_params, params_from_direction, tangent_basis

__all__ = ["StartOptions", "cold_start", "rolling_costs", "rolling_data", "rolling_fit"]


@dataclass(frozen=True)
class StartOptions:
    """Settings of :func:`cold_start` (angles in rad of ray direction, curvature in 1/m)."""

    fit_rate: float = 50.0
    """Rate (Hz) of the samples the fit uses (every k-th sample of the log, k ≥ 1)."""
    max_growth: int = 16
    """The window grows (doubling) to at most this many times the requested one while a contact is undetermined."""
    subset_growth: int = 4
    """The same limit for the fits that leave one finger out (:func:`cold_start`)."""
    max_fit_samples: int = 200
    """A longer window is fitted on every k-th sample so that at most this many are used."""
    n_carry: int = 3
    """Distinct fits of a window carried as the starts of the next, longer one."""
    min_relative_std: float = 1e-3
    """Floor of the residual's scale σ relative to the RMS whitened twist (the estimators' floor): noise-free
    data leave the kinematics' own error, which is no white noise and must not make a direction look pinned."""
    n_seeds: int = 48
    """Seeds scored by the rolling cost (besides the identifications and the facing points)."""
    n_refine: int = 6
    """Starts refined by Levenberg–Marquardt."""
    max_iter: int = 30
    """Most Levenberg–Marquardt iterations."""
    screen_iter: int = 8
    """Iterations every start of the first window gets before the best distinct ones are refined."""
    cost_rtol: float = 1e-3
    """A fit stops once a step lowers the cost by less than this fraction of the residual variance σ² (the
    σ² floor below, or the fit's own cost per degree of freedom where that is larger: a misfit's)."""
    curvatures: tuple[float, ...] = (0.0, 25.0, 80.0)
    """Starting values of the object curvature (1/m); each contact start is refined from each."""
    max_curvature: float = 500.0
    """Upper bound of the curvature (1/m)."""
    max_point_std: float = 0.25
    """A direction is undetermined when the contact point's standard deviation along it exceeds this fraction of the tip size."""
    undetermined_std: float = 1.0
    """Standard deviation (rad) given to undetermined directions: the contact could be anywhere on the tip's side."""
    misfit_ratio: float = 10.0
    """A fit misfits when its cost per degree of freedom exceeds this many times what the noise explains (a
    given twist covariance: 1) or, as the window grows, this many times the shorter window's: the model of
    every listed finger rolling on one rigid object does not hold there (a finger not touching, a contact
    lost for a moment, slip). Fits that hold give 0.02–1.1, misfits 370–9000 (tuning seeds 0–4)."""
    probe_angles: tuple[float, ...] = (0.6, 1.2)
    """Before a window's answer is accepted, each contact is displaced by these angles (rad of ray direction,
    both ways along both tangent axes) and everything refitted from there: a second minimum of the cost that
    the starts missed (on a 12 mm tip 1.2 rad is 14 mm) then counts against the answer as the starts' do.
    Empty: no probes."""
    alt_min_distance: float = 0.05
    """Fits whose contact points differ by less than this fraction of the tip size are the same solution."""
    identify_tol: float = 1e-6
    """The fixed-contact identifications among the starts stop at this relative cost decrease and largest step
    (rad; a hundredth of it for the relative gradient): they are starting points that the rolling fit refines,
    and converging them to round-off (:class:`kincontact.identify.IdentifyOptions`' 1e-14) took half again as
    many iterations, a sixth of the start's time (changes of the starts below 4e-4 rad, tuning seeds 0–4)."""

    def __post_init__(self):  # every field checked by its type (kincontact._validate.check_options)
        check_options(self, nonnegative=("min_relative_std", "cost_rtol", "alt_min_distance"))
        if not 0 < self.identify_tol < 1e-2:
            raise InputError(f"StartOptions.identify_tol: expected a small positive number, got {self.identify_tol!r}")
        for name in ("probe_angles", "curvatures"):
            v = getattr(self, name)
            low_ok = name == "curvatures"  # a curvature may be 0 (a plane), an angle may not
            if not isinstance(v, tuple) or not all(
                isinstance(a, (int, float)) and np.isfinite(a) and (a >= 0 if low_ok else a > 0) for a in v
            ):
                what = "non-negative curvatures (1/m)" if low_ok else "positive angles (rad)"
                raise InputError(f"StartOptions.{name}: expected a tuple of {what}, got {v!r}")


def _rolled(rd: RolloutData, idx: np.ndarray, s: np.ndarray, kappa: float, jacobian: bool = True, E: np.ndarray | None = None):
    """One rollout (:func:`kincontact.rollout.rollout`, compiled) of contacts ``s (n, 3)`` at sample ``idx[0]``
    with the object curvature ``kappa`` (1/m, shared): the whitened residual ``(W·6n,)`` and, with
    ``jacobian``, its exact derivative ``(W·6n, 2n+1)`` w.r.t. the tangent coordinates of each ray direction
    about ``s`` (:func:`kincontact.measure.retract`; ``E`` its tangent basis ``(n, 3, 2)`` if computed already)
    and the curvature (else None)."""
    n = s.shape[0]
    kap = np.full(n, float(kappa))
    if not jacobian:
        return rollout(rd, idx, s, kap).residual.ravel(), None
    D = 2 * n + 1
    E = tangent_basis(s) if E is None else E
    # d retract(s, δ)/dδ at δ = 0 is the tangent basis: finger i's block in columns 2i, 2i + 1 (the (3, 2) blocks
    # written as one (n, 3, n, 2) array's diagonal)
    ds0 = np.zeros((n, 3, D))
    blocks = ds0[:, :, : 2 * n].reshape(n, 3, n, 2)
    for i in range(n):
        blocks[i, :, i] = E[i]
    dk = np.zeros((n, D))
    dk[:, D - 1] = 1.0
    tr = rollout(rd, idx, s, kap, ds0, dk)
    return tr.residual.ravel(), tr.dresidual.reshape(-1, D)  # pyright: ignore[reportOptionalMemberAccess]  # with sensitivities


def rolling_data(log: FingertipLog, scene: Scene, stop: int) -> RolloutData:
    """The first ``stop`` samples of ``log`` in the rollout's layout (for :func:`rolling_fit`'s ``data``)."""
    lg = log.slice(slice(0, int(stop)))
    return RolloutData.from_problem(Problem.from_log(lg, scene), lg.t, lg.twists)


def rolling_costs(data: RolloutData, idx: np.ndarray, starts: np.ndarray, kappas: np.ndarray) -> np.ndarray:
    """Cost (sum of squared whitened residuals) of each start ``(S, n, 3)`` rolled through the samples ``idx``
    of ``data`` with the curvatures ``kappas (S,)`` (1/m)."""
    idx = np.asarray(idx, dtype=np.int64)
    return np.array([np.sum(_rolled(data, idx, s, k, jacobian=False)[0] ** 2) for s, k in zip(starts, kappas)])


def rolling_fit(
    log: FingertipLog,
    scene: Scene,
    idx: np.ndarray,
    starts: np.ndarray,
    kappas: np.ndarray | None = None,
    options: StartOptions | None = None,
    *,
    max_iter: int | None = None,
    cost_tol: float = 0.0,
    cost_rtol: float = 0.0,
    data: RolloutData | None = None,
) -> dict:
    """Fit the contacts at sample ``idx[0]`` and one object curvature to the samples ``idx`` of ``log``
    with the contacts rolling (module docstring), from each of ``starts (S, n, 3)`` (ray directions) with
    the curvatures ``kappas (S,)`` (1/m; default 0). Each start stops after ``max_iter`` iterations (default
    ``options.max_iter``) or an accepted step that lowers the cost by less than ``cost_tol`` or ``cost_rtol``
    times its cost per degree of freedom (a fit that misfits, whose residual variance is far above the noise's,
    then stops as early in units of that variance as one that fits does in the noise's). ``data``: the
    log's samples from 0 to at least ``idx[-1]`` in the rollout's layout (:func:`rolling_data`), to build
    once for many fits; None: built here.

    Returns a dict: ``s (n, 3)`` the best fit's ray directions at ``idx[0]``, ``kappa`` (1/m), ``cost``
    (whitened), ``dof``, ``JtJ (2n+1, 2n+1)`` (Gauss–Newton, tangent coordinates
    at ``s`` then curvature), ``costs (S,)`` of every start's fit, ``s_all (S, n, 3)``.
    """
    opt = options or StartOptions()
    n = scene.n
    idx = np.asarray(idx, dtype=np.int64)
    if data is None:
        data = rolling_data(log.slice(slice(int(idx[0]), int(idx[-1]) + 1)), scene, int(idx[-1] - idx[0]) + 1)
        idx = idx - idx[0]
    S0 = np.asarray(starts, dtype=float)
    G = S0.shape[0]
    D = 2 * n + 1
    s = S0.copy()
    kap = np.zeros(G) if kappas is None else np.clip(np.asarray(kappas, dtype=float), 0.0, opt.max_curvature)
    E0 = tangent_basis(s)  # one batched call (per start it costs more than the start's small rollout)
    rJ = [_rolled(data, idx, s[g], kap[g], E=E0[g]) for g in range(G)]
    r = np.stack([x[0] for x in rJ])
    J = np.stack([x[1] for x in rJ])  # pyright: ignore[reportCallIssue, reportArgumentType]  # with the Jacobian
    cost = np.sum(r**2, axis=1)
    lam = np.full(G, 1e-3)
    active = np.ones(G, dtype=bool)
    # residual degrees of freedom: per sample 6n components minus the contact velocities and the object twist
    per = 6 * n - sum(ct.n_free for ct in scene.contact_types) - 6
    dof = max(len(idx) * per - D, 1)
    for _ in range(opt.max_iter if max_iter is None else max_iter):
        if not active.any():
            break
        ids = np.flatnonzero(active)
        Ja = J[ids]
        Jt = np.swapaxes(Ja, 1, 2)
        A = Jt @ Ja  # batched BLAS (einsum's loops cost more than the rollouts at these sizes)
        g = (Jt @ r[ids][..., None])[..., 0]
        scale = np.maximum(np.trace(A, axis1=1, axis2=2) / D, np.finfo(float).tiny)
        M = A + (lam[ids] * scale)[:, None, None] * np.eye(D)
        step = -np.linalg.solve(M, g[..., None])[..., 0]
        st = step[:, : 2 * n].reshape(-1, n, 2)
        big = np.linalg.norm(st, axis=-1).max(axis=-1)
        shrink = np.minimum(1.0, 0.3 / np.maximum(big, 1e-300))
        s_try = retract(s[ids], st * shrink[:, None, None])
        k_try = np.clip(kap[ids] + step[:, -1] * shrink, 0.0, opt.max_curvature)
        E_try = tangent_basis(s_try)
        for q, gi in enumerate(ids):
            # the trial's Jacobian comes with its residual (one rollout); it is kept if the step is taken
            r_q, J_q = _rolled(data, idx, s_try[q], k_try[q], E=E_try[q])
            c_try = float(np.sum(r_q**2))
            if c_try < cost[gi]:
                rel = (cost[gi] - c_try) / max(cost[gi], 1e-300)
                s[gi], kap[gi], cost[gi] = s_try[q], k_try[q], c_try
                r[gi], J[gi] = r_q, J_q
                lam[gi] = max(lam[gi] / 3, 1e-9)
                drop = rel * cost[gi] / max(1.0 - rel, 1e-300)  # the decrease, from the new cost and rel
                if rel < 1e-10 or big[q] * shrink[q] < 1e-9 or drop < max(cost_tol, cost_rtol * cost[gi] / dof):
                    active[gi] = False
            else:
                lam[gi] *= 4.0
                if lam[gi] > 1e10:
                    active[gi] = False
    best = int(np.argmin(cost))
    Jb = J[best]
    return {
        "s": s[best],
        "kappa": float(kap[best]),
        "cost": float(cost[best]),
        "dof": dof,
        "JtJ": Jb.T @ Jb,
        "costs": cost,
        "s_all": s,
        "kappa_all": kap,
    }


def _starts(log: FingertipLog, scene: Scene, k: int, opt: StartOptions) -> list[np.ndarray]:
    """Candidate contacts at the first sample: fixed-contact identifications and the facing points."""
    out = []
    tol = opt.identify_tol
    id_opt = replace(IdentifyOptions(), cost_tol=tol, step_tol=tol, grad_tol=1e-2 * tol)
    for kk in sorted({k, max(k // 4, 8)}):
        if kk > log.m or kk < 2:
            continue
        res = identify(log.slice(slice(0, kk)), scene, options=id_opt)
        out.append(res.s)
        out.extend(direction_from_params(a.u) for a in res.report.alternatives)
    return out


def cold_start(log: FingertipLog, scene: Scene, window: int = 40, prior_std: float = np.deg2rad(10.0), options: StartOptions | None = None):
    """Initial contacts at the first sample without a guess; see :func:`_cold_start_all` for the fit.

    A listed finger that does not touch the object at the start (one that never touches, or touches late)
    corrupts a fit that assumes every finger in contact: its window grows to the limit and nothing ends
    determined. When that happens with four or more fingers, the start is fitted again without each finger
    in turn (windows of at most ``options.subset_growth`` times the first); if leaving out one finger lets
    the others be determined — or, when the fit of every finger does not fit the data at all, if it is the
    only finger without which the model fits the others (whatever they leave undetermined) — that finger
    is taken as out of contact at the start: it starts facing the other tips with the undetermined standard
    deviation (``info["out_at_start"]`` names it), and the estimators' presence test then decides whether it
    touches. Returns ``(u0, P0, info)`` as :func:`_cold_start_all` does.
    """
    opt = options or StartOptions()
    u0, P0, info = _cold_start_all(log, scene, window, prior_std, opt)
    n = scene.n
    if info["determined"].all() or n < 4:
        return u0, P0, info
    sub_opt = replace(opt, max_growth=min(opt.max_growth, opt.subset_growth))
    found, fitting = [], []
    for i in range(n):
        keep = [f for j, f in enumerate(scene.finger_names) if j != i]
        u_i, P_i, info_i = _cold_start_all(log.select(keep), scene.select(keep), window, prior_std, sub_opt)
        if not info_i.get("misfit", False):
            fitting.append((info_i["window"], info_i["cost_per_dof"], i, u_i, P_i, info_i))
            if info_i["determined"].all():
                found.append(fitting[-1])
    # a model that fits the others only without one finger names that finger even where the first samples
    # leave the others undetermined (a grasp whose first motion pins little); two such fingers name neither
    if not found and info.get("misfit", False) and len(fitting) == 1:
        found = fitting
        why = "the only finger without which the model fits the others"
    else:
        why = "the others are determined only without it"
    if not found:
        return u0, P0, info
    _, _, i, u_i, P_i, info_i = min(found, key=lambda c: (c[0], c[1]))
    rest = [j for j in range(n) if j != i]
    u = u0.copy()
    u[rest] = u_i
    u[i] = params_from_direction(_facing(log, scene, info_i["window"])[i][None])[0]
    P = np.zeros((2 * n, 2 * n))
    idx = np.concatenate([[2 * j, 2 * j + 1] for j in rest])
    P[np.ix_(idx, idx)] = P_i
    _undetermined(P, i, opt.undetermined_std)
    det = np.zeros(n, dtype=bool)
    det[rest] = info_i["determined"]
    name = scene.finger_names[i]
    how = info_i["how"] + f"; {name} left out: not in contact at the start ({why})"
    out = dict(info_i, how=how, u=u, determined=det, out_at_start=[name])
    return u, P, out


def _cold_start_all(log: FingertipLog, scene: Scene, window: int, prior_std: float, opt: StartOptions):
    """Initial contacts at the first sample, every finger taken as touching (module docstring), from the first
    ``window`` samples, the window doubling (up to ``options.max_growth`` times) while a contact is undetermined.

    Returns ``(u0 (n, 2), P0 (2n, 2n), info)``: chart parameters (rad), the covariance of the tangent
    coordinates of the ray directions at ``u0`` (rad², the fit's own, module docstring; ``prior_std`` (rad)
    is the largest standard deviation a direction the fit determines may keep — one the fit pins less
    counts as undetermined), and ``info`` with ``how`` (what was done), ``u``, ``kappa`` (the fitted object
    curvature, 1/m), ``window`` (samples used: the estimates before it ends are the start, which used them),
    ``determined (n,)``, ``cost_per_dof``.
    """
    if not isinstance(log, FingertipLog):
        raise InputError(f"cold_start: expected a FingertipLog, got {type(log).__name__}")
    if log.n != scene.n:
        raise InputError(f"finger count mismatch: the log has {log.n} fingers, the scene {scene.n}")
    window = int(window)
    if window < 2:
        raise InputError(f"cold_start: window must be at least 2 samples, got {window}")
    if not (np.isfinite(prior_std) and prior_std > 0):
        raise InputError(f"cold_start: prior_std must be a positive number, got {prior_std}")
    n, m = scene.n, log.m
    dt = float(np.median(np.diff(log.t[: min(m, 101)]))) if m > 1 else 1.0
    dec0 = max(1, round(1.0 / (opt.fit_rate * dt)))
    sizes = np.array([sf.size for sf in scene.surfaces])
    known = log.twist_cov is not None
    k = min(window, m)
    limit = min(m, opt.max_growth * window)
    # first window: many starts
    idx = np.arange(0, k, dec0)
    # one problem for every fit's samples (all in the first `limit`); its first k samples are the first window's
    # problem (the whitening and z are per sample), its z the floors' energies
    lg = log.slice(slice(0, limit))
    pb = Problem.from_log(lg, scene)
    data = RolloutData.from_problem(pb, lg.t, lg.twists)
    seeds = cold_start_seeds(pb.subset(slice(0, k)), opt.n_seeds, np.random.default_rng(0))
    order = np.argsort(rolling_costs(data, idx, seeds, np.zeros(len(seeds))))
    starts = _starts(log, scene, k, opt)
    cand = np.array(starts + [seeds[g] for g in order[: max(opt.n_refine - len(starts), 2)]])
    kc = np.repeat(np.asarray(opt.curvatures, dtype=float), len(cand))

    floors: dict[int, float] = {}  # floor2 by window (asked several times per window; a problem per call)

    def floor2(k):
        """σ² floor: min_relative_std of the RMS whitened twist of the first k samples (a given covariance: 1)."""
        if k not in floors:
            f = opt.min_relative_std**2 * float(np.sum(pb.z[:k] ** 2)) / (k * 6 * n)
            floors[k] = max(f, 1.0) if known else f
        return floors[k]

    # a cost change far below one noise variance (or a misfit's residual variance) changes nothing that matters
    def stop_tol(k):
        return opt.cost_rtol * floor2(k)

    def search(idx, k):
        """All starts a few iterations on the samples ``idx``, then the best distinct ones to convergence."""
        tol, rtol = stop_tol(k), opt.cost_rtol
        starts = np.tile(cand, (len(opt.curvatures), 1, 1))
        fit = rolling_fit(log, scene, idx, starts, kc, opt, max_iter=opt.screen_iter, cost_tol=tol, cost_rtol=rtol, data=data)
        keep = _distinct(fit, scene, sizes, opt, 2 * opt.n_carry)
        return rolling_fit(log, scene, idx, fit["s_all"][keep], fit["kappa_all"][keep], opt, cost_tol=tol, cost_rtol=rtol, data=data)

    k_first = k
    fit = search(idx, k)
    prev = None
    misfit = cut = False
    while True:
        raw = fit["cost"] / fit["dof"]
        if prev is not None and (
            raw > opt.misfit_ratio * max(prev[0]["cost"] / prev[0]["dof"], floor2(prev[1]))
            # or the noise explains far less than the fit leaves (a misfit however gradually the windows got worse)
            or (known and raw > opt.misfit_ratio * floor2(k))
        ):
            # the samples the longer window added do not fit (a contact lost for a moment, a finger touching,
            # slip): keep the shorter window's answer and what it leaves undetermined, and stop growing
            fit, k, s0, s2, P, det = prev
            cut = True
            break
        if prev is None and known and raw > opt.misfit_ratio * floor2(k):
            # the first window already misfits: its point means nothing, and more samples of a model that
            # does not hold would not help (cold_start then tries leaving each finger out)
            s0, s2 = fit["s"], max(raw, floor2(k))
            P = np.eye(2 * n) * opt.undetermined_std**2
            misfit = True
            det = np.zeros(n, dtype=bool)
            break
        s0, s2, P, det = _judge(fit, scene, max(raw, floor2(k)), sizes, opt, prior_std)
        if (det.all() or k >= limit) and det.any() and opt.probe_angles:
            # about to be accepted: look for minima the starts missed around it
            fit = _probed(log, scene, idx, fit, opt, stop_tol(k), data)
            if k > k_first:
                # and the first window's starts again on this window: its minima need not descend from the
                # few fits carried through the growth
                fit = _merged(fit, search(idx, k))
            s0, s2, P, det = _judge(fit, scene, max(fit["cost"] / fit["dof"], floor2(k)), sizes, opt, prior_std)
        if det.all() or k >= limit:
            break
        prev = (fit, k, s0, s2, P, det)
        # a longer window, warm-started from the best distinct fits of this one
        k = min(2 * k, limit)
        dec = max(dec0, int(np.ceil(k / opt.max_fit_samples)))
        idx = np.arange(0, k, dec)
        keep = _distinct(fit, scene, sizes, opt, opt.n_carry)
        fit = rolling_fit(
            log, scene, idx, fit["s_all"][keep], fit["kappa_all"][keep], opt, cost_tol=stop_tol(k), cost_rtol=opt.cost_rtol, data=data
        )
    if not det.all():
        # what the data leave open starts at the prior guess that a grasp squeezes the object between the
        # tips: the tip point facing the other tips (the first of cold_start_seeds), with the large std
        s0 = s0.copy()
        facing = _facing(log, scene, k)
        for i in np.flatnonzero(~det):
            s0[i] = facing[i]
            _undetermined(P, i, opt.undetermined_std)
    u0 = params_from_direction(s0)
    how = (
        f"batch identification of rolling contacts over the first {k} samples "
        f"(curvature {fit['kappa']:.3g} 1/m, cost/dof {s2:.3g})"
    )
    if misfit:
        how += "; the model does not fit these samples (a listed finger not touching?)"
    if cut:
        how += f"; the samples after the first {k} do not fit (a contact lost, a finger touching, slip): the window stops there"
    if not det.all():
        how += "; not determined there, started facing the other tips: " + ", ".join(np.array(scene.finger_names)[~det])
    return u0, P, {"how": how, "u": u0, "kappa": fit["kappa"], "window": k, "determined": det, "cost_per_dof": s2, "misfit": misfit}


def _judge(fit: dict, scene: Scene, s2: float, sizes: np.ndarray, opt: StartOptions, max_std: float):
    """What a window's fits determine: ``(s0, s2, P, det)`` with ``s0`` the best fit, ``P``, ``det`` as
    :func:`_covariance` gives them at the residual scale ``s2``, and the fingers whose contact another of the
    fits puts elsewhere at a cost within what the noise explains (a second minimum) undetermined."""
    n = scene.n
    s0 = fit["s"]
    P, det = _covariance(fit["JtJ"], s0, scene, s2, sizes, opt, max_std)
    tol = chi2_ppf(0.95, 2 * n + 1) * s2
    pts = np.stack([sf.point(fit["s_all"][:, i]) for i, sf in enumerate(scene.surfaces)], axis=1)
    best_pts = np.stack([sf.point(s0[i]) for i, sf in enumerate(scene.surfaces)])
    for g in np.flatnonzero(fit["costs"] - fit["cost"] <= tol):
        far = np.linalg.norm(pts[g] - best_pts, axis=-1) > opt.alt_min_distance * sizes
        for i in np.flatnonzero(far & det):
            det[i] = False
            _undetermined(P, i, opt.undetermined_std)
    return s0, s2, P, det


def _probed(log: FingertipLog, scene: Scene, idx: np.ndarray, fit: dict, opt: StartOptions, cost_tol: float, data) -> dict:
    """``fit`` with the probe fits added (``StartOptions.probe_angles``): from the best fit with one contact at
    a time displaced by each angle both ways along both tangent axes, every contact and the curvature refitted.
    If a probe ends lower than the best, it becomes the best (its ``s``, ``kappa``, ``cost``, ``JtJ``)."""
    n = scene.n
    s = fit["s"]
    E = tangent_basis(s)
    starts = []
    for i in range(n):
        for a in opt.probe_angles:
            for d in (E[i, :, 0], -E[i, :, 0], E[i, :, 1], -E[i, :, 1]):
                p = s.copy()
                p[i] = np.cos(a) * s[i] + np.sin(a) * d
                starts.append(p)
    kap = np.full(len(starts), fit["kappa"])
    return _merged(fit, rolling_fit(log, scene, idx, np.array(starts), kap, opt, cost_tol=cost_tol, cost_rtol=opt.cost_rtol, data=data))


def _merged(fit: dict, other: dict) -> dict:
    """Two :func:`rolling_fit` results on the same samples as one: the lower best (its ``s``, ``kappa``, ``cost``,
    ``JtJ``) and every fit of both (``s_all``, ``kappa_all``, ``costs``: ``fit``'s first)."""
    out = dict(other) if other["cost"] < fit["cost"] else dict(fit)
    for key in ("s_all", "kappa_all", "costs"):
        out[key] = np.concatenate([fit[key], other[key]])
    return out


def _facing(log: FingertipLog, scene: Scene, k: int) -> np.ndarray:
    """The tip points facing the other tips over the first ``k`` samples (ray directions ``(n, 3)``): the
    prior guess that a grasp squeezes the object between the tips (the first of ``cold_start_seeds``)."""
    return cold_start_seeds(Problem.from_log(log.slice(slice(0, min(log.m, k))), scene), 1, np.random.default_rng(0))[0]


def _undetermined(P: np.ndarray, i: int | np.integer, std: float) -> None:
    """Give finger ``i`` the undetermined standard deviation ``std`` (rad) in ``P (2n, 2n)``, uncorrelated, in place."""
    P[2 * i : 2 * i + 2, :] = 0.0
    P[:, 2 * i : 2 * i + 2] = 0.0
    P[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = np.eye(2) * std**2


def _distinct(fit: dict, scene: Scene, sizes: np.ndarray, opt: StartOptions, count: int) -> np.ndarray:
    """Indices of the ``count`` best fits whose contacts differ (by ``alt_min_distance`` of the tip size)."""
    order = np.argsort(fit["costs"])
    pts = np.stack([sf.point(fit["s_all"][:, i]) for i, sf in enumerate(scene.surfaces)], axis=1)
    chosen: list[int] = []
    for g in order:
        if all(np.any(np.linalg.norm(pts[g] - pts[c], axis=-1) > opt.alt_min_distance * sizes) for c in chosen):
            chosen.append(int(g))
        if len(chosen) >= count:
            break
    return np.array(chosen)


def _covariance(JtJ: np.ndarray, s: np.ndarray, scene: Scene, s2: float, sizes: np.ndarray, opt: StartOptions, max_std: float):
    """Covariance ``(2n, 2n)`` of the tangent coordinates (curvature marginalised) and which fingers the
    fit determines; a direction with a standard deviation above ``max_std`` (rad) or a point standard
    deviation above ``opt.max_point_std`` of the tip size is undetermined and gets ``opt.undetermined_std``."""
    n = scene.n
    lam, Q = np.linalg.eigh(0.5 * (JtJ + JtJ.T))
    tol = 1e-12 * max(lam.max(), 1e-300)
    C = (Q * np.where(lam > tol, s2 / np.maximum(lam, tol), 0.0)) @ Q.T
    Cs = C[: 2 * n, : 2 * n]
    Cs = 0.5 * (Cs + Cs.T)
    E = _point_maps(s, scene)  # (n, 3, 2)
    lam2, Q2 = np.linalg.eigh(Cs)
    null = lam <= tol
    det = np.ones(n, dtype=bool)
    out = np.zeros_like(Cs)
    for k in range(2 * n):
        v = Q2[:, k].reshape(n, 2)
        std = np.sqrt(max(lam2[k], 0.0)) * np.linalg.norm(np.einsum("fia,fa->fi", E, v), axis=-1)
        loose = np.any(std > opt.max_point_std * sizes) or lam2[k] > max_std**2 or (null[: 2 * n].any() and lam2[k] == 0.0)
        var = lam2[k]
        if loose:  # the linearisation means nothing beyond the tip: the contact is somewhere on its side
            det &= ~(np.sum(v**2, axis=-1) > 0.05)
            var = opt.undetermined_std**2
        out += var * np.outer(Q2[:, k], Q2[:, k])
    return out, det


def _point_maps(s: np.ndarray, scene: Scene) -> np.ndarray:
    """Derivative of each contact point (tip coordinates) w.r.t. the tangent step of its ray direction, ``(n, 3, 2)``."""
    E = tangent_basis(s)
    return np.stack([sf.point_jacobian(s[i][None])[0] @ E[i] for i, sf in enumerate(scene.surfaces)])
