"""Online contact observer (paper section 4): track rolling contacts sample by sample.

Each cycle takes one sample of fingertip poses and ``LOCAL_WORLD_ALIGNED`` twists
(``docs/conventions.md``) and returns the contact estimate for that instant:

1. **Dynamic step** (from the previous cycle to this one): every contact moves over its fingertip with
   Montana's contact equation ``ċ_f = (S_f + S_o)⁻¹ (ω × n + S_o v)`` (:func:`kincontact.contact.rolling_rates`)
   driven by the previous cycle's estimated relative twist; the object's shape operator ``S_o`` is that of
   a sphere of curvature ``object_curvature`` (0: a plane, the paper's choice). The covariance is carried
   along and grows by the process noise (eq. 11's ``C_z``).
2. **Levenberg–Marquardt step** on ``χ = |residual|²/σ² + |d(s)|²_{P⁻¹}``: the measurement term is the
   inconsistency of :mod:`kincontact.measure` for this sample (object twist and contact velocities
   eliminated), the second the prior from the dynamic step. The posterior covariance is the inverse of
   χ's Gauss–Newton Hessian.
3. **Consistency check** per finger: the increase of the fit's cost when the finger is added to the
   others (a leave-one-out test, exact from per-finger parts of the normal equations). A finger whose
   increase is both statistically significant and a sizeable part of its own measured motion is flagged
   inconsistent (lifted off, slipping) and left out of this cycle's estimate.

:class:`Observer` is the streaming interface (one sample in, one :class:`Estimate` out); :func:`observe`
runs it over a log and returns the same numbers as arrays.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.stats import chi2

from ._linalg import EYE2, EYE3, cross
from ._validate import as_array, check_instance, check_log_and_scene, check_options, check_rotations
from .contact import ContactType, relative_curvature_pinv
from .errors import InputError
from .logs import FingertipLog
from .measure import Problem, evaluate, relative_twists, retract, whitening
from .presence import Presence, classify_fingers, leave_one_out
from .scene import Scene
from .start import cold_start
from .surfaces import direction_from_params, params_from_direction, tangent_basis

__all__ = ["ObserverOptions", "Estimate", "Observer", "ObserverResult", "observe", "leave_one_out", "cold_start"]


@dataclass(frozen=True)
class ObserverOptions:
    """Settings of the :class:`Observer` (angles in rad of ray direction, times in s, curvature in 1/m)."""

    prior_std: float = np.deg2rad(10.0)
    """Initial standard deviation of each contact's tangent coordinates."""
    process_std: float = 0.02
    """Random-walk process noise of the contacts, rad/√s."""
    rolling_rate_uncertainty: float = 0.05
    """Relative uncertainty of the predicted rolling speed beyond what the curvature state explains."""
    object_curvature: float = 0.0
    """Curvature of the object at the contacts for the dynamic step (prior mean when estimated); 0 = plane."""
    estimate_curvature: bool = True
    """Estimate each contact's object curvature online (an isotropic curvature per finger, ≥ 0), from how
    the measured contacts move compared with the prediction. False: the fixed ``object_curvature``."""
    shared_curvature: bool = False
    """Estimate one curvature shared by all contacts (one object of roughly uniform curvature)."""
    curvature_std: float = 40.0
    """Prior standard deviation of the estimated curvatures (1/m)."""
    curvature_process_std: float = 2.0
    """Random-walk process noise of the curvatures, (1/m)/√s."""
    max_curvature: float = 500.0
    """Upper bound of the estimated curvatures (1/m)."""
    measurement_std: float | None = None
    """Scale σ of the whitened residual. None: 1 with a given twist covariance, else estimated online."""
    min_relative_std: float = 1e-3
    """Lower bound of an estimated σ relative to the RMS of the whitened twists."""
    max_iter: int = 3
    """Most Levenberg–Marquardt iterations per cycle (the paper: settles at one)."""
    iter_step_tol: float = 1e-4
    """A cycle's iterations stop after a step below this (rad): in steady state one iteration."""
    false_alarm: float = 1e-4
    """False-alarm probability of the per-finger consistency test."""
    min_inconsistency: float = 0.05
    """... and the inconsistency must exceed this fraction of the finger's own whitened twist energy."""
    noise_memory: float = 50.0
    """Number of cycles over which the online noise estimate averages."""
    init_window: int = 40
    """Samples used by :func:`observe` to initialise by batch identification when no ``u0`` is given."""
    presence_span: float = 0.1
    """Time span (s) over which the contact-presence test pools each finger's evidence (:mod:`kincontact.presence`)."""

    def __post_init__(self):  # every field checked by its type (kincontact._validate.check_options)
        check_options(
            self,
            nonnegative=(
                "process_std",
                "rolling_rate_uncertainty",
                "curvature_process_std",
                "min_relative_std",
                "iter_step_tol",
                "min_inconsistency",
            ),
            real=("object_curvature",),
            probability=("false_alarm",),
        )


@dataclass(frozen=True)
class Estimate:
    """The observer's estimate at one instant (finger index first).

    ``s (n, 3)`` ray directions, ``u (n, 2)`` chart parameters (rad), ``contact_point_tip (n, 3)`` m,
    ``contact_point_world (n, 3)`` m, ``normal_world (n, 3)``, ``point_cov_tip (n, 3, 3)`` m²,
    ``object_lin_vel (3,)`` m/s and ``object_ang_vel (3,)`` rad/s (``WORLD``), ``consistent (n,)``,
    ``inconsistency (n,)`` (leave-one-out cost increase in units of σ²), ``curvature (n,)`` (1/m, the
    object curvature used at each contact), ``iterations``.
    """

    t: float
    s: np.ndarray
    u: np.ndarray
    contact_point_tip: np.ndarray
    contact_point_world: np.ndarray
    normal_world: np.ndarray
    point_cov_tip: np.ndarray
    object_lin_vel: np.ndarray
    object_ang_vel: np.ndarray
    consistent: np.ndarray
    inconsistency: np.ndarray
    curvature: np.ndarray
    iterations: int
    chi2: float = 0.0
    """Measurement cost at the estimate in units of σ² (expected ≈ the residual dimension when consistent)."""
    in_contact: np.ndarray | None = None
    """``(n,)`` the fingers judged to touch the object (pooled presence test, :mod:`kincontact.presence`)."""


class Observer:
    """Streaming contact observer for one scene (see the module docstring).

    ``u0 (n, 2)``: initial chart parameters (rad) or ``s0 (n, 3)``: initial ray directions; ``P0``:
    optional initial covariance ``(2n, 2n)`` of the tangent coordinates.
    """

    def __init__(self, scene: Scene, u0=None, *, s0=None, options: ObserverOptions | None = None, P0=None):
        self.scene = scene = check_instance(scene, Scene, "Observer: scene")
        self.options = opt = ObserverOptions() if options is None else check_instance(options, ObserverOptions, "Observer: options")
        n = scene.n
        if s0 is None:
            if u0 is None:
                raise InputError("Observer: an initial estimate u0 (n, 2) or s0 (n, 3) is needed")
            u0 = as_array(u0, "u0", (n, 2))
            s0 = direction_from_params(u0)
        s0 = as_array(s0, "s0", (n, 3))
        self.s = s0 / np.linalg.norm(s0, axis=-1, keepdims=True)
        # curvature states: one per contact, one shared by all, or none (fixed); _kmap: finger -> state
        self._kmap = np.zeros(n, dtype=int) if opt.shared_curvature else np.arange(n)
        self._nk = (1 if opt.shared_curvature else n) if opt.estimate_curvature else 0
        self.kappa = np.full(max(self._nk, 1), float(opt.object_curvature))
        N = 2 * n + self._nk
        self.P = np.zeros((N, N))
        self.P[: 2 * n, : 2 * n] = np.eye(2 * n) * opt.prior_std**2 if P0 is None else as_array(P0, "P0", (2 * n, 2 * n))
        if self._nk:
            self.P[2 * n :, 2 * n :] = np.eye(self._nk) * opt.curvature_std**2
        self._t = None
        self._rel = None  # (w_rel (n,3) world, v_rel (n,3) world, R (n,3,3)) of the last cycle
        self._in_contact = np.ones(n, dtype=bool)
        self._sigma2 = None
        self._W0 = whitening(scene, 1, n, None)
        self._chi = [chi2.ppf(1 - opt.false_alarm, k) for k in range(1, 7 * n)]
        self._presence = Presence(n, opt.presence_span, opt.false_alarm, opt.min_inconsistency)

    # ---- the cycle ---------------------------------------------------------------------------
    def update(self, t: float, R: np.ndarray, p: np.ndarray, twists: np.ndarray, twist_cov=None, *, check: bool = True) -> Estimate:
        """One cycle with the sample at time ``t`` (s): ``R (n,3,3)`` world ← tip, ``p (n,3)`` m, ``twists (n,6)``
        ``LOCAL_WORLD_ALIGNED`` (v, ω); optional ``twist_cov (n,6,6)``. Returns the :class:`Estimate` at ``t``."""
        sc, opt = self.scene, self.options
        n = sc.n
        if check:
            R = as_array(R, "tip_rot", (n, 3, 3))
            check_rotations(R, "tip_rot")
            p = as_array(p, "tip_pos", (n, 3))
            twists = as_array(twists, "twists", (n, 6))
            if twist_cov is not None:
                twist_cov = as_array(twist_cov, "twist_cov", (n, 6, 6))
        if self._t is not None:
            if not t > self._t:
                raise InputError(f"observer: time must increase (got {t} after {self._t})")
            self._predict(t - self._t)
        self._t = float(t)
        W = self._W0 if twist_cov is None else whitening(sc, 1, n, twist_cov[None])
        pb = Problem.build(sc, R[None], p[None], twists[None], W)
        energy_f = np.sum(pb.z[0] ** 2, axis=-1)  # (n,)
        sigma2 = self._noise(pb, twist_cov is not None)
        prior = (self.s.copy(), self.P[: 2 * n, : 2 * n].copy())

        # consistency is judged at the prediction, before the data can pull the estimate
        ev0 = evaluate(pb, prior[0][None])
        bad, stat = self._consistency(ev0, sigma2, energy_f)
        if bad.any():
            mask = (~bad).astype(float)[None]
            pb = pb.weighted(mask=mask)
            ev0 = None
        s, Pdd, ev, iters, T, d, Lam = self._lm(pb, sigma2, *prior, ev0=ev0)
        self._posterior(s, Pdd, T, d, Lam)
        self._in_contact = ~bad
        if twist_cov is None and opt.measurement_std is None:
            self._learn_noise(ev, bad)
        # quantities of eq. 10 and what the next dynamic step needs
        V = ev.V[0, 0]
        w_o = V[3:]
        v_o = V[:3] - cross(w_o, pb.centroid[0])
        c_tip = ev.c_tip[0]
        cw = p + (R @ c_tip[..., None])[..., 0]
        self._rel = (*relative_twists(V, pb.centroid[0], p, twists, cw), R)
        E = tangent_basis(self.s)
        dc = np.stack([surf.point_jacobian(self.s[i]) @ E[i] for i, surf in enumerate(sc.surfaces)])
        Pb = np.stack([self.P[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] for i in range(n)])
        cov = dc @ Pb @ np.swapaxes(dc, -1, -2)
        return Estimate(
            t=float(t),
            s=self.s.copy(),
            u=params_from_direction(self.s),
            contact_point_tip=c_tip.copy(),
            contact_point_world=cw,
            normal_world=ev.normal[0, 0].copy(),
            point_cov_tip=cov,
            object_lin_vel=v_o,
            object_ang_vel=w_o.copy(),
            consistent=~bad,
            inconsistency=stat,
            curvature=self._kappa_f(),
            iterations=iters,
            chi2=float(ev.cost[0] / sigma2),
            in_contact=self._presence.in_contact.copy(),
        )

    # ---- pieces ------------------------------------------------------------------------------
    def _lm(self, pb: Problem, sigma2: float, s_pred: np.ndarray, P_pred: np.ndarray, ev0=None):
        """Levenberg–Marquardt on χ over the tangent coordinates.

        Returns ``(s, P_δδ posterior, evaluation, iterations, T, d, Λ)``: ``T = E_predᵀ E(s)`` (block diagonal),
        ``d`` the posterior's tangent coordinates about the prediction and ``Λ`` the prior information.

        Each iteration takes a Gauss–Newton step from the last Jacobian and evaluates the trial point
        (without Jacobian when it is the last); a step that increases χ is retried with damping.
        """
        n = self.scene.n
        E_pred = tangent_basis(s_pred)
        Lam = np.linalg.inv(P_pred)
        s = s_pred
        ev = evaluate(pb, s[None]) if ev0 is None else ev0
        jac_ev = ev
        chi = ev.cost[0] / sigma2
        d = np.zeros(2 * n)
        T = np.eye(2 * n)
        lam = 0.0
        iters = 0
        tries = 0
        while iters < self.options.max_iter and tries < self.options.max_iter + 3:
            tries += 1
            H = jac_ev.JtJ[0] / sigma2 + T.T @ Lam @ T
            g = jac_ev.Jte[0] / sigma2 + T.T @ (Lam @ d)
            step = -np.linalg.solve(H + lam * np.diag(np.diag(H)), g)
            if np.abs(step).max() < 1e-12:
                break
            s_try = retract(s[None], step.reshape(1, n, 2))[0]
            ev_try = evaluate(pb, s_try[None], jacobian=False)
            d_try = np.sum(E_pred * (s_try - s_pred)[..., None], axis=1).reshape(-1)
            chi_try = ev_try.cost[0] / sigma2 + d_try @ Lam @ d_try
            if chi_try <= chi + d @ Lam @ d or lam > 1e6:
                iters += 1
                s, ev, chi, d = s_try, ev_try, ev_try.cost[0] / sigma2, d_try
                T = _blockdiag(np.swapaxes(E_pred, -1, -2) @ tangent_basis(s))
                lam = 0.0
                if np.abs(step).max() < self.options.iter_step_tol or iters >= self.options.max_iter:
                    break
                jac_ev = ev = evaluate(pb, s[None])
            else:
                lam = max(10 * lam, 1e-3)
        # posterior covariance from the latest Jacobian (at the final point, or one step before it)
        H = jac_ev.JtJ[0] / sigma2 + T.T @ Lam @ T
        P = np.linalg.inv(H)
        return s, 0.5 * (P + P.T), ev, iters, T, d, Lam

    def _posterior(self, s, Pdd, T, d, Lam):
        """Set the state from the δ-posterior and update the curvatures through their correlation with δ.

        The measurement sees only δ; the curvatures follow from the Gaussian conditional
        ``κ | δ`` of the predicted joint distribution (exact for a linear-Gaussian ``κ``–``δ`` relation).
        """
        n = self.scene.n
        if not self._nk:
            self.s, self.P = s, Pdd
            return
        P = self.P
        Pkd = P[2 * n :, : 2 * n]
        K = Pkd @ Lam  # (n_κ, 2n); Λ = P_δδ⁻¹ of the prediction
        self.kappa = np.clip(self.kappa + K @ d, 0.0, self.options.max_curvature)
        Pdd_prior_coords = T @ Pdd @ T.T
        Pkk = P[2 * n :, 2 * n :] - K @ Pkd.T + K @ Pdd_prior_coords @ K.T
        Pkd_new = K @ Pdd_prior_coords @ np.linalg.inv(T).T
        Pn = np.empty_like(P)
        Pn[: 2 * n, : 2 * n] = Pdd
        Pn[2 * n :, : 2 * n] = Pkd_new
        Pn[: 2 * n, 2 * n :] = Pkd_new.T
        Pn[2 * n :, 2 * n :] = 0.5 * (Pkk + Pkk.T)
        self.s, self.P = s, Pn

    def _consistency(self, ev, sigma2, energy_f):
        """Flag fingers out of contact or inconsistent in this sample (:func:`kincontact.presence.classify_fingers`)."""
        k = np.array([ct.n_free for ct in self.scene.contact_types])
        return classify_fingers(self._t, ev.Hf[0, 0], ev.gf[0, 0], ev.cf[0, 0],  # pyright: ignore[reportArgumentType]  # _t: set by update()
                                self._presence, k, sigma2, energy_f, self._chi, self.options.min_inconsistency)

    def _kappa_f(self) -> np.ndarray:
        """The object curvature used at each finger's contact (1/m), ``(n,)``."""
        return self.kappa[self._kmap] if self._nk else np.full(self.scene.n, self.kappa[0])

    def _noise(self, pb: Problem, given: bool) -> float:
        opt = self.options
        if opt.measurement_std is not None:
            return opt.measurement_std**2
        if given:
            return 1.0
        floor = max((opt.min_relative_std**2) * pb.energy / pb.z[0].size, 1e-300)
        return floor if self._sigma2 is None else max(self._sigma2, floor)

    def _learn_noise(self, ev, bad):
        k = sum(ct.n_free for i, ct in enumerate(self.scene.contact_types) if not bad[i])
        dim = 6 * int((~bad).sum()) - k - 6
        if dim <= 0:
            return
        est = float(ev.cost[0]) / dim
        a = 1.0 / self.options.noise_memory
        self._sigma2 = est if self._sigma2 is None else (1 - a) * self._sigma2 + a * est

    def _predict(self, dt: float):
        """Dynamic step over ``dt`` seconds (Montana's contact equations) and covariance propagation."""
        if self._rel is None or dt <= 0:
            return
        sc, opt = self.scene, self.options
        n = sc.n
        w_rel, v_rel, R = self._rel
        c = np.empty((n, 3))
        nrm = np.empty((n, 3))
        S_f = np.empty((n, 3, 3))
        for i, surf in enumerate(sc.surfaces):
            c[i] = surf.point(self.s[i])
            nrm[i] = surf.normal(c[i])
            S_f[i] = surf.shape_operator(c[i])
        nn = nrm[:, :, None] * nrm[:, None, :]
        Pt = EYE3 - nn
        kf = self._kappa_f()
        kap = kf[:, None, None]
        Rt = np.swapaxes(R, -1, -2)
        w_tip = (Rt @ w_rel[..., None])[..., 0]
        sliding = np.array([ct is ContactType.SLIDING for ct in sc.contact_types])
        v_tip = (Pt @ (Rt @ v_rel[..., None]))[..., 0] * sliding[:, None]
        rhs = cross(w_tip, nrm) + kf[:, None] * v_tip
        # least-norm inverse on the tangent plane: a direction without relative curvature (a capsule's side
        # on a flat object) gets no rolling rate instead of an infinite one
        Ainv = relative_curvature_pinv(S_f, kap * Pt, nrm)
        cdot = (Pt @ (Ainv @ rhs[..., None]))[..., 0] * self._in_contact[:, None]
        c_new = c + cdot * dt
        rn = np.linalg.norm(c_new, axis=-1, keepdims=True)
        s_new = c_new / rn
        dcdk = (Pt @ (Ainv @ (v_tip - cdot)[..., None]))[..., 0] * dt
        dsdk = (dcdk - s_new * np.sum(s_new * dcdk, axis=-1, keepdims=True)) / rn
        E_new = tangent_basis(s_new)
        E_old = tangent_basis(self.s)
        rate = np.linalg.norm(cdot, axis=-1)
        size = np.array([sf.size for sf in sc.surfaces])
        q = opt.process_std**2 * dt + (opt.rolling_rate_uncertainty * rate * dt / size) ** 2
        q = q + (~self._in_contact) * (10 * opt.process_std) ** 2 * dt
        N = self.P.shape[0]
        F = np.eye(N)
        Q = np.zeros((N, N))
        ar = np.arange(n)
        F[: 2 * n, : 2 * n].reshape(n, 2, n, 2)[ar, :, ar, :] = np.swapaxes(E_new, -1, -2) @ E_old
        Q[: 2 * n, : 2 * n].reshape(n, 2, n, 2)[ar, :, ar, :] = q[:, None, None] * EYE2
        if self._nk:
            dk = (np.swapaxes(E_new, -1, -2) @ dsdk[..., None])[..., 0] * self._in_contact[:, None]  # (n, 2)
            for i in range(n):
                F[2 * i : 2 * i + 2, 2 * n + self._kmap[i]] = dk[i]
            Q[2 * n :, 2 * n :] = np.eye(self._nk) * opt.curvature_process_std**2 * dt
        self.s = np.where(self._in_contact[:, None], s_new, self.s)
        self.P = F @ self.P @ F.T + Q


def _blockdiag(blocks: np.ndarray) -> np.ndarray:
    n = blocks.shape[0]
    out = np.zeros((2 * n, 2 * n))
    for i in range(n):
        out[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blocks[i]
    return out


@dataclass(frozen=True)
class ObserverResult:
    """Per-sample observer output over a log (sample first, then finger); see :class:`Estimate`.

    ``cycle_time (m,)`` holds the wall-clock seconds of each cycle.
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
    init: dict = field(default_factory=dict)

    @classmethod
    def from_estimates(cls, finger_names, estimates, cycle_time, init=None) -> "ObserverResult":
        """Stack a sequence of :class:`Estimate` (one per sample) into a result."""
        names = [f.name for f in fields(cls) if f.name not in ("finger_names", "cycle_time", "init")]
        arrays = {k: np.array([getattr(e, k) for e in estimates]) for k in names}
        return cls(tuple(finger_names), cycle_time=np.asarray(cycle_time), init=init or {}, **arrays)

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
            **({"robust_weight": self.init["robust_weight"]} if "robust_weight" in self.init else {}),
        }

    def summary(self) -> str:
        """A readable summary: the method, per finger the share of samples in contact and consistent, the
        final contact (chart parameters) and its standard deviation, and how the run was initialised."""
        m = len(self.t)
        method = self.init.get("estimator", "observer")
        lines = [
            f"{method}: {m} samples over {self.t[-1] - self.t[0]:.3f} s, median time per sample {np.median(self.cycle_time) * 1e6:.0f} µs",
            f"{'finger':>16} {'in contact':>10} {'consistent':>10} {'final lon[deg]':>14} {'final colat[deg]':>16} {'std[mm]':>8}",
        ]
        for i, name in enumerate(self.finger_names):
            std = np.sqrt(max(np.trace(self.point_cov_tip[-1, i]), 0)) * 1e3
            lines.append(
                f"{name:>16} {100 * self.in_contact[:, i].mean():9.1f}% {100 * self.consistent[:, i].mean():9.1f}% "
                f"{np.rad2deg(self.u[-1, i, 0]):14.2f} {np.rad2deg(self.u[-1, i, 1]):16.2f} {std:8.3f}"
            )
        if self.init:
            lines.append(f"initialised by {self.init.get('how', '?')}")
        noise = self.init.get("noise")
        if noise:
            lines.append(
                f"noise: joint angles {noise['q_std_median']:.2g} rad ({noise['q_source']}), "
                f"joint velocities {noise['qd_std_median']:.2g} rad/s ({noise['qd_source']}); median over joints"
            )
        return "\n".join(lines)


def observe(
    log: FingertipLog,
    scene: Scene,
    u0=None,
    options: ObserverOptions | None = None,
    progress: bool = False,
) -> ObserverResult:
    """Run the :class:`Observer` over a fingertip log (fingers in the scene's order).

    Without ``u0 (n, 2)`` the observer starts from a batch identification over the first
    ``options.init_window`` samples (a cold start). That identification assumes the contacts fixed over the
    window; if they already roll there it can start millimetres off, and fingers the window does not
    determine start at the tip point facing the others (both said in ``result.init``). An estimate from
    test motions with fixed contacts (:func:`kincontact.identify`) is the better start.

    The streaming :meth:`Observer.update` called on the same samples gives the same numbers.
    """
    check_log_and_scene(log, scene, "observe")
    options = ObserverOptions() if options is None else check_instance(options, ObserverOptions, "observe: options")
    P0 = None
    if u0 is None:
        u0, P0, init = cold_start(log, scene, options.init_window, options.prior_std)
    else:
        init = {"how": "the given u0", "u": np.asarray(u0, dtype=float)}
    obs = Observer(scene, u0, options=options, P0=P0)
    it = range(log.m)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="observer", unit="sample", leave=False, disable=None)  # none when stderr is not a terminal
    V = log.twists
    estimates, times = [], []
    for j in it:
        t0 = time.perf_counter()
        estimates.append(
            obs.update(log.t[j], log.tip_rot[j], log.tip_pos[j], V[j], None if log.twist_cov is None else log.twist_cov[j], check=False)
        )
        times.append(time.perf_counter() - t0)
    return ObserverResult.from_estimates(scene.finger_names, estimates, np.array(times), init)
