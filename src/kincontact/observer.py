"""Online contact observer (paper section 4): track rolling contacts sample by sample.

Each cycle takes one sample of fingertip poses and ``LOCAL_WORLD_ALIGNED`` twists
(``docs/conventions.md``) and returns the contact estimate for that instant:

1. **Dynamic step** (from the previous cycle to this one): every contact moves over its fingertip with
   Montana's contact equation ``ċ_f = (S_f + S_o)⁻¹ (ω × n + S_o v)`` (:func:`kincontact.contact.rolling_rates`)
   driven by the previous cycle's estimated relative twist; the object's shape operator ``S_o`` is that of
   a sphere of curvature ``object_curvature`` (0: a plane, the paper's choice). The covariance is carried
   along and grows by the process noise (eq. 11's ``C_z``).
2. **Consistency check** per finger, at the prediction: the increase of the fit's cost when the finger is
   added to the others (a leave-one-out test, exact from per-finger parts of the normal equations). A finger
   whose increase is both statistically significant and a sizeable part of its own measured motion is
   flagged inconsistent (lifted off, slipping) and left out of this cycle's estimate; the pooled
   contact-presence test (:mod:`kincontact.presence`) gives ``in_contact``.
3. **Levenberg–Marquardt correction** (:func:`kincontact.solver.minimize`, the one solver: a worse step is
   never taken; ``Estimate.status`` says why it stopped) on ``½χ``, ``χ = |residual|²/σ² + |d(s)|²_{P⁻¹}``:
   the measurement term is the inconsistency of :mod:`kincontact.measure` for this sample (object twist and
   contact velocities eliminated), the second the prior from the dynamic step. The posterior covariance is
   the inverse of χ's Gauss–Newton Hessian at the final point.

:class:`Observer` is the streaming interface (one sample in, one :class:`Estimate` out); :func:`observe`
runs it over a log and returns the same numbers as arrays. The whole cycle runs compiled
(:mod:`kincontact.observer_kernels`, one call per sample) unless ``KINCONTACT_KERNELS=numpy`` selects the
numpy code below, the reference it is tested against; the first compile takes one to two minutes (2 cores) and
is cached on disk (once per machine).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ._linalg import EYE2, EYE3, chi2_ppf, cross
from ._validate import as_array, check_instance, check_log_and_scene, check_options, check_rotations
from .contact import CURVATURE_RCOND, ContactType, relative_curvature_pinv
from .convexity import mark_undetermined
from .errors import InputError
from .logs import FingertipLog
from .measure import COV_FLOOR, RANK_RTOL, SHIFT_RTOL, Problem, evaluate, relative_twists, retract, whitening
from .presence import Presence, classify_fingers, leave_one_out
from .result import InitInfo, ObserverResult
from .scene import Scene
from .solver import LMOptions, Prior, Status, minimize
from .start import cold_start
from .surfaces import direction_from_params, params_from_direction, tangent_basis

__all__ = ["ObserverOptions", "Estimate", "Observer", "ObserverResult", "InitInfo", "observe", "leave_one_out", "cold_start", "compiled"]


def compiled() -> bool:
    """Whether new observers run the compiled cycle (:mod:`kincontact.observer_kernels`): numba importable and
    ``KINCONTACT_KERNELS`` not ``numpy``. Read when an :class:`Observer` is made."""
    try:
        from .kernels import backend
    except ModuleNotFoundError as exc:  # pragma: no cover - only on installs without numba
        if exc.name in ("numba", "llvmlite"):
            return False
        raise
    return backend() == "numba"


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
    """Most Levenberg–Marquardt iterations per cycle (:func:`kincontact.solver.minimize`; the paper: settles at one)."""
    iter_step_tol: float = 1e-4
    """A cycle's iterations stop after an accepted step below this (rad per contact): in steady state one iteration."""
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
    presence_ratio: float = 0.0
    """A finger is out of contact only if its pooled inconsistency is also more than this many times the
    consistent fingers' per degree of freedom (:mod:`kincontact.presence`; 0: no such condition, the default;
    see :class:`kincontact.window.WindowOptions`)."""
    convexity: float | None = 2.0
    """:func:`observe` reports a contact impossible, and undetermined, when another touching finger's contact
    lies more than this many standard deviations behind its tangent plane (:mod:`kincontact.convexity`; as
    :attr:`kincontact.window.WindowOptions.convexity`). None: no such test (an object that is not convex)."""
    max_point_std: float | None = 0.25
    """:func:`observe` reports a contact undetermined when its point standard deviation along some direction
    exceeds this fraction of the tip's size (as :attr:`kincontact.window.WindowOptions.max_point_std`). None:
    not marked."""

    def __post_init__(self):  # every field checked by its type (kincontact._validate.check_options)
        check_options(
            self,
            nonnegative=(
                "convexity",
                "max_point_std",
                "process_std",
                "rolling_rate_uncertainty",
                "curvature_process_std",
                "min_relative_std",
                "iter_step_tol",
                "min_inconsistency",
                "presence_ratio",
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
    object curvature used at each contact), ``iterations`` (of the Levenberg–Marquardt correction).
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
    status: Status = Status.MAX_ITER
    """Why the cycle's Levenberg–Marquardt correction stopped (:class:`kincontact.solver.Status`)."""
    sigma2: float = 1.0
    """The residual scale σ² of this cycle (whitened units; 1 with a given twist covariance)."""


_new = object.__new__  # a module global: one attribute look-up less per cycle


class _PackedEstimate(Estimate):
    """An :class:`Estimate` of the compiled cycle: its arrays are views into the kernel's one output array
    (``_vals``, ``_flags``; :data:`kincontact.observer_kernels.OUT_LAYOUT`), made on first access (building
    twelve arrays per cycle cost more than the rest of the Python side)."""

    def _view(self, name: str):
        d = self.__dict__
        v = d.get("_v_" + name)
        if v is None:
            n, vals, flags = d["_n"], d["_vals"], d["_flags"]
            if name == "object_lin_vel":
                v = vals[-6:-3]
            elif name == "object_ang_vel":
                v = vals[-3:]
            elif name == "consistent":
                v = flags[:n]
            elif name == "in_contact":
                v = flags[n:]
            else:
                a, b, shape = d["_layout"][name]
                v = vals[a:b].reshape(shape)
            d["_v_" + name] = v
        return v


for _name in ("s", "u", "contact_point_tip", "contact_point_world", "normal_world", "point_cov_tip", "inconsistency",
              "curvature", "object_lin_vel", "object_ang_vel", "consistent", "in_contact"):
    setattr(_PackedEstimate, _name, property(lambda self, _k=_name: self._view(_k),
                                             lambda self, v, _k=_name: self.__dict__.__setitem__("_v_" + _k, v)))


def _kernel_array(a) -> np.ndarray:
    """``a`` as the compiled cycle takes it: float64, C-contiguous and writable (a read-only view, e.g. a slice of a
    log's read-only covariance, is another argument type to numba: the cycle would be compiled a second time)."""
    a = np.ascontiguousarray(a, dtype=float)
    return a if a.flags.writeable else a.copy()


class Observer:
    """Streaming contact observer for one scene (see the module docstring).

    ``u0 (n, 2)``: initial chart parameters (rad) or ``s0 (n, 3)``: initial ray directions; ``P0``:
    optional initial covariance ``(2n, 2n)`` of the tangent coordinates.

    The cycle runs compiled (:mod:`kincontact.observer_kernels`, one call per sample) when :func:`compiled`
    holds at construction and the scene's surfaces are built-in closed forms (sphere, ellipsoid, capsule);
    otherwise the numpy reference below, which gives the same numbers to round-off.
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
        self.s = np.ascontiguousarray(s0 / np.linalg.norm(s0, axis=-1, keepdims=True))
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
        self._lm_options = LMOptions(max_iter=opt.max_iter, step_tol=opt.iter_step_tol)
        self._kernel = self._compiled_state() if compiled() else None
        if self._kernel is not None:
            return
        self._rel = None  # (w_rel (n,3) world, v_rel (n,3) world, R (n,3,3)) of the last cycle
        self._in_contact = np.ones(n, dtype=bool)
        self._sigma2 = None
        self._W0 = whitening(scene, 1, n, None)
        self._chi = [chi2_ppf(1 - opt.false_alarm, k) for k in range(1, 7 * n)]
        self._presence = Presence(n, opt.presence_span, opt.false_alarm, opt.presence_ratio, opt.min_inconsistency)

    @property
    def is_compiled(self) -> bool:
        """Whether this observer runs the compiled cycle."""
        return self._kernel is not None

    # ---- the cycle ---------------------------------------------------------------------------
    def update(self, t: float, R: np.ndarray, p: np.ndarray, twists: np.ndarray, twist_cov=None, *, check: bool = True) -> Estimate:
        """One cycle with the sample at time ``t`` (s): ``R (n,3,3)`` world ← tip, ``p (n,3)`` m, ``twists (n,6)``
        ``LOCAL_WORLD_ALIGNED`` (v, ω); optional ``twist_cov (n,6,6)``. Returns the :class:`Estimate` at ``t``."""
        if check:
            n = self.scene.n
            R = as_array(R, "tip_rot", (n, 3, 3))
            check_rotations(R, "tip_rot")
            p = as_array(p, "tip_pos", (n, 3))
            twists = as_array(twists, "twists", (n, 6))
            if twist_cov is not None:
                twist_cov = as_array(twist_cov, "twist_cov", (n, 6, 6))
        if self._t is not None and not t > self._t:
            raise InputError(f"observer: time must increase (got {t} after {self._t})")
        if self._kernel is not None:
            f = _kernel_array
            return self.update_arrays(float(t), f(R), f(p), f(twists), None if twist_cov is None else f(twist_cov))
        sc, opt = self.scene, self.options
        n = sc.n
        if self._t is not None:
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
        s, Pdd, ev, iters, T, d, Lam, status = self._lm(pb, sigma2, *prior, ev0=ev0)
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
            status=status,
            sigma2=float(sigma2),
        )

    # ---- the compiled cycle --------------------------------------------------------------------
    def _compiled_state(self):
        """The fixed arrays of the compiled cycle (:func:`kincontact.observer_kernels.cycle_kernel`), or None when
        the scene has a surface the kernel does not evaluate or too many fingers."""
        from . import observer_kernels as ok
        from .kernels import SURF_GIVEN, scene_codes

        sc, opt = self.scene, self.options
        n = sc.n
        ct, kind, par, todo, n_free = scene_codes(tuple(sc.surfaces), tuple(sc.contact_types))
        if todo.size or n > ok.MAX_FINGERS or np.any(kind == SURF_GIVEN):
            return None
        codes = np.ascontiguousarray(np.stack([ct, kind, np.asarray(n_free), self._kmap]).astype(np.int64))
        geom = np.ascontiguousarray(np.c_[par, [sf.size for sf in sc.surfaces]], dtype=float)
        lm = self._lm_options
        cfg = np.zeros(ok.CFG_SIZE)
        cfg[ok.C_L] = sc.L
        cfg[ok.C_PROCESS] = opt.process_std
        cfg[ok.C_RATE_UNC] = opt.rolling_rate_uncertainty
        cfg[ok.C_KAPPA_PROCESS] = opt.curvature_process_std
        cfg[ok.C_KAPPA_MAX] = opt.max_curvature
        cfg[ok.C_MEAS_STD] = np.nan if opt.measurement_std is None else opt.measurement_std
        cfg[ok.C_MIN_REL_STD] = opt.min_relative_std
        cfg[ok.C_STEP_TOL] = lm.step_tol
        cfg[ok.C_MIN_INC] = opt.min_inconsistency
        cfg[ok.C_NOISE_MEMORY] = opt.noise_memory
        cfg[ok.C_SPAN] = opt.presence_span
        cfg[ok.C_PRESENCE_RATIO] = opt.presence_ratio
        cfg[ok.C_CURV_RCOND] = CURVATURE_RCOND
        cfg[ok.C_RANK_RTOL] = RANK_RTOL
        cfg[ok.C_SHIFT_RTOL] = SHIFT_RTOL
        cfg[ok.C_COV_FLOOR] = COV_FLOOR
        cfg[ok.C_MAX_ITER] = lm.max_iter
        cfg[ok.C_NK] = self._nk
        cfg[ok.C_COST_TOL] = lm.cost_tol
        cfg[ok.C_GRAD_TOL] = lm.grad_tol
        cfg[ok.C_ZERO_RTOL] = lm.zero_cost_rtol
        cfg[ok.C_DAMPING_INIT] = lm.damping_init
        cfg[ok.C_MAX_DAMPING] = lm.max_damping
        cfg[ok.C_MAX_STEP] = np.nan if lm.max_step is None else lm.max_step
        # scene, settings and state in two buffers (one kernel argument each); s, P, kappa become views into them
        fst, ist, v = ok.state_arrays(n, self._nk)
        v["codes"][:], v["geom"][:], v["cfg"][:] = codes, geom, cfg
        v["s"][:], v["P"][:], v["kappa"][:] = self.s, self.P, self.kappa
        self.s, self.P, self.kappa = v["s"], v["P"], v["kappa"]
        v["flt"][:] = (np.nan, np.nan, 0.0, 0.0)
        v["incon"][:] = 1.0
        v["pin"][:] = 1.0
        st = {
            **v,
            "fst": fst,
            "ist": ist,
            "nocov": np.zeros((n, 6, 6)),
            "status": [Status(v) for v in ok.STATUS_ORDER],
            "layout": {},
            "work": ok.work_arrays(n, self.P.shape[0]),
        }
        o = 0
        for name, k, shape in ok.OUT_LAYOUT:
            st["layout"][name] = (o, o + n * k, (n, *shape))
            o += n * k
        # what every cycle reads, as attributes (a dict look-up each costs more than the attribute)
        self._n, self._layout, self._status, self._nocov = n, st["layout"], st["status"], st["nocov"]
        self._ring(st, 64)
        return st

    def _ring(self, st: dict, cap: int) -> None:
        """(Re)allocate the presence ring buffer with room for ``cap`` samples, keeping its contents in order."""
        n = self.scene.n
        rt, rf, rd = np.zeros((cap, 3)), np.zeros((cap, n, 3)), np.zeros((cap, n), dtype=np.int64)
        if "ring_t" in st:
            head, count = (int(v) for v in st["ring_i"])
            old = st["ring_t"].shape[0]
            idx = (head + np.arange(count)) % old
            rt[:count], rf[:count], rd[:count] = st["ring_t"][idx], st["ring_f"][idx], st["ring_dof"][idx]
            st["ring_i"][:] = (0, count)
        st["ring_t"], st["ring_f"], st["ring_dof"] = rt, rf, rd
        # thresholds chi2_{1-α}(max(k, 1)) for every pooled dof the buffer can reach (≤ 6 per sample)
        st["chi"] = chi2_ppf(1 - self.options.false_alarm, np.maximum(np.arange(6 * cap + 7), 1))
        # the kernel's arguments after the sample, in its order (rebuilt when the buffer grows)
        self._tail = (st["fst"], st["ist"], st["chi"], rt, rf, rd, *st["work"])

    def update_arrays(self, t: float, R: np.ndarray, p: np.ndarray, twists: np.ndarray, twist_cov: np.ndarray | None) -> Estimate:
        """The compiled cycle on a sample given as it needs it (float64 C-contiguous arrays of the shapes of
        :meth:`update`, ``t`` a float after the last cycle's), with nothing checked or converted: for a caller that
        builds the sample itself, e.g. :class:`kincontact.tracker.Tracker`. Only when :attr:`is_compiled`."""
        if twist_cov is None:
            out = self._cycle(t, R, p, twists, self._nocov, False, *self._tail)
        else:
            out = self._cycle(t, R, p, twists, twist_cov, True, *self._tail)
        if out[0]:
            if out[0] == 1:
                raise InputError("twist_cov: covariance matrices must be symmetric positive semidefinite")
            st = self._kernel
            assert st is not None
            self._ring(st, 2 * st["ring_t"].shape[0])  # full: room for the next cycle's sample
        self._t = t
        e = _new(_PackedEstimate)
        e.__dict__.update(_vals=out[4], _flags=out[5], _n=self._n, _layout=self._layout, t=t, iterations=out[1], chi2=out[3],
                          status=self._status[out[2]], sigma2=out[6])
        return e

    @staticmethod
    def _cycle(*args):
        from .observer_kernels import cycle_kernel

        Observer._cycle = staticmethod(cycle_kernel)  # pyright: ignore[reportAttributeAccessIssue]  # bound once: later cycles call the kernel directly
        return cycle_kernel(*args)

    # ---- pieces ------------------------------------------------------------------------------
    def _lm(self, pb: Problem, sigma2: float, s_pred: np.ndarray, P_pred: np.ndarray, ev0=None):
        """Levenberg–Marquardt (:func:`kincontact.solver.minimize`) on ``½χ = cost/(2σ²) + ½|d|²_Λ`` over the tangent
        coordinates, ``d`` the tangent coordinates about the prediction, ``Λ`` the prior information.

        Returns ``(s, P_δδ posterior, evaluation at s, iterations, T, d, Λ, status)``: ``P_δδ`` the inverse of the
        final Gauss–Newton Hessian, ``T = E_predᵀ E(s)`` (block diagonal).
        """
        n = self.scene.n
        E_pred = tangent_basis(s_pred)
        Et = np.swapaxes(E_pred, -1, -2)
        Lam = np.linalg.inv(P_pred)
        seen: list = []  # (point, evaluation) of every call: the result's evaluation is looked up by identity

        def local(s):
            return np.sum(E_pred * (s - s_pred)[..., None], axis=1).reshape(-1), _blockdiag(Et @ tangent_basis(s))

        def fun(s):
            ev = ev0 if (ev0 is not None and not seen) else evaluate(pb, s[None])
            seen.append((s, ev))
            return 0.5 * ev.cost[0] / sigma2, ev.Jte[0] / sigma2, ev.JtJ[0] / sigma2

        res = minimize(fun, s_pred, form="normal", retract=lambda s, dl: retract(s[None], dl.reshape(1, n, 2))[0],
                       prior=Prior(s_pred, Lam, local), options=self._lm_options, block=2)
        ev = next(e for x, e in seen if x is res.x)
        d, T = local(res.x)
        if res.status is Status.NON_FINITE:  # nothing learnt from this sample
            return res.x, P_pred, ev, res.iterations, T, d, Lam, res.status
        P = np.linalg.inv(res.hessian)
        return res.x, 0.5 * (P + P.T), ev, res.iterations, T, d, Lam, res.status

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

    The streaming :meth:`Observer.update` called on the same samples gives the same numbers, but for the
    contacts this function then marks undetermined over the result (``init["undetermined"]``,
    ``init["impossible"]``, their covariances widened: :func:`kincontact.convexity.mark_undetermined` with
    ``options.convexity`` and ``options.max_point_std``), a step the control-loop cycle leaves out.
    """
    check_log_and_scene(log, scene, "observe")
    options = ObserverOptions() if options is None else check_instance(options, ObserverOptions, "observe: options")
    P0 = None
    if u0 is None:
        u0, P0, init = cold_start(log, scene, options.init_window, options.prior_std)
    else:
        init = InitInfo(how="the given u0", u=np.asarray(u0, dtype=float))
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
    res = ObserverResult.from_estimates(scene.finger_names, estimates, np.array(times), InitInfo.from_dict(init))
    mark_undetermined(res, scene, log.tip_rot, options.convexity, options.max_point_std)
    return res
