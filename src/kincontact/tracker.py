"""Live contact tracking from joint angles: one joint sample in, one contact estimate out.

:class:`Tracker` is the streaming form of :func:`kincontact.estimate_joint_log` with ``method="observer"``:
per joint sample it computes the fingertip poses and Jacobians (the hand's kinematics), the tip twists
``J q̇`` and their covariance (joint-velocity noise through ``J``, joint-angle noise through ``∂(J q̇)/∂q``
and the tip-position error, :meth:`kincontact.hands.base.Hand.kinematics_with_derivatives`, as
:meth:`kincontact.hands.base.Hand.fingertip_log`), the observer cycle
(:class:`kincontact.observer.Observer`, compiled) and the contact-presence test. On the same joint log, with
the same noise model and start, it gives the batch observer's numbers (:func:`kincontact.observe` on the
log's fingertip log, ``tests/test_tracker.py``; the pipeline's backward cross-check has no streaming form).

Kinematics. Where the hand has compiled kinematics (:meth:`kincontact.hands.base.Hand.compiled_kinematics`:
Pinocchio models and the built-in chains with revolute, prismatic and fixed joints; checked equal to the
backend's at construction) a sample's poses, twists and covariance are one numba call, the sample's
plausibility checks included; otherwise, and with ``KINCONTACT_KERNELS=numpy``, the hand's own kinematics.
The two agree to round-off (1e-16 relative; on the chain hands, whose own ``∂(J q̇)/∂q`` is by central
differences, to those differences' ~1e-10).

Velocities. Given ``qd`` is used as it is. Without it the velocity of a sample is the batch pipeline's
derivative (:func:`kincontact.signals.joint_velocities` without a cutoff: three-point differences exact for
quadratics), which needs the *next* sample: the tracker then runs one sample behind -- ``update`` at
``t_j`` returns the estimate at ``t_{j-1}`` (``est.t`` says which) -- and :meth:`Tracker.finish` gives the
last sample's estimate (one-sided difference) at the end of a stream.

Noise. The batch pipeline estimates the joint noise from the whole log (:mod:`kincontact.noise`); a stream
has no whole log. The tracker takes the noise when it is given (``noise=`` a :class:`~kincontact.noise.JointNoise`,
e.g. the batch call's, or ``joint_noise`` / ``velocity_noise`` in the options), and otherwise estimates it
online with the same robust estimator: over the first ``options.warmup`` samples before the first estimate
(they are buffered and then processed, so nothing is lost), then again every ``options.noise_every`` samples
over the last ``options.noise_window`` samples. Chosen over a recursive estimate because it is the batch
estimator itself on a sliding window: a constant noise level gives the batch figure, a changing one is
followed within a window.

Start. With ``u0`` the observer starts there; without it from a batch identification over the warm-up
samples (:func:`kincontact.start.cold_start`, as :func:`kincontact.observe` does over its first
``init_window`` samples; the batch call may lengthen that window when the contacts are not determined
there, the tracker cannot look ahead).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ._validate import MAX_MAGNITUDE, as_array, check_instance, check_options
from .errors import InputError
from .hands.base import Hand
from .logs import FingertipLog
from .noise import JointNoise, estimate_joint_noise
from .observer import Estimate, Observer, ObserverOptions, compiled
from .result import InitInfo, ObserverResult
from .scene import Scene
from .start import cold_start

__all__ = ["Tracker", "TrackerOptions"]

_F64 = np.dtype(np.float64)  # a float64 vector's dtype is this object: the fast path tests identity


@dataclass(frozen=True)
class TrackerOptions:
    """Settings of a :class:`Tracker` (noise in rad, rad/s; counts in samples)."""

    observer: ObserverOptions = field(default_factory=ObserverOptions)
    """The observer's settings."""
    joint_noise: float | None = None
    """Joint-angle noise standard deviation (rad), a hint to the online estimate (as the pipeline's); None: estimated."""
    velocity_noise: float | None = None
    """Measured joint-velocity noise standard deviation (rad/s), a hint likewise; None: estimated (or derived)."""
    warmup: int = 40
    """Samples buffered before the first estimate when the noise is estimated online or there is no ``u0``."""
    noise_window: int = 400
    """Samples the online noise estimate looks back over."""
    noise_every: int = 50
    """The online noise estimate is renewed every this many samples."""
    angle_noise: bool = True
    """Propagate the joint-angle noise into the twist covariance (as the batch pipeline), with the hand's
    :meth:`~kincontact.hands.base.Hand.kinematics_with_derivatives` (analytic on Pinocchio hands, else 2·nq
    extra Jacobians per sample); False skips it (no longer the batch call's numbers)."""

    def __post_init__(self):
        check_options(self)
        for name in ("warmup", "noise_window", "noise_every"):
            if getattr(self, name) < 1:
                raise InputError(f"TrackerOptions.{name}: expected a positive integer, got {getattr(self, name)!r}")
        if self.warmup < 12 or self.noise_window < 12:
            raise InputError("TrackerOptions: warmup and noise_window need at least 12 samples (the noise estimator's minimum)")


class Tracker:
    """Streaming contact estimates from joint samples of ``hand`` (module docstring).

    ``fingers``: names of the hand's fingers to track (default all); ``u0 (n, 2)``: initial chart parameters
    (rad) of those fingers; ``noise``: a known :class:`~kincontact.noise.JointNoise` (else from the options'
    hints, else estimated online). ``keep`` keeps every estimate for :meth:`result`.
    """

    def __init__(self, hand: Hand, fingers: list[str] | None = None, options: TrackerOptions | None = None, *, u0=None,
                 noise: JointNoise | None = None, keep: bool = True):
        self.hand = check_instance(hand, Hand, "Tracker: hand")
        self.options = opt = TrackerOptions() if options is None else check_instance(options, TrackerOptions, "Tracker: options")
        scene = Scene(tuple(hand.finger_names), tuple(hand.surfaces), "rolling_twist")  # pyright: ignore[reportArgumentType]  # one type for all
        if fingers is not None:
            scene = scene.select(fingers)
        self.scene = scene
        rows = [list(hand.finger_names).index(f) for f in scene.finger_names]
        self._rows = slice(None) if rows == list(range(hand.n)) else np.array(rows)  # a slice: no copies
        self.u0 = None if u0 is None else as_array(u0, "u0", (scene.n, 2))
        if noise is not None:
            noise = check_instance(noise, JointNoise, "Tracker: noise")
        self.noise = noise
        self._fixed_noise = noise is not None
        self._noise_now = noise
        self._vars: tuple = (None, None, None)  # (noise model, its qd and q variances) for the compiled kinematics
        self._first_done = False
        self._prev3 = None
        self.keep = bool(keep)
        self.observer: Observer | None = None
        self.estimates: list[Estimate] = []
        self.cycle_time: list[float] = []
        self._derived: bool | None = None
        self._pending: deque = deque()  # (t, q, qd or None) not yet differentiable
        self._raw: deque = deque(maxlen=max(opt.noise_window, opt.warmup))  # (t, q, qd) for the online noise
        self._warm: list = []  # ready samples buffered before the start
        self._since_noise = 0
        self._t_last: float | None = None
        self._init: InitInfo | None = None
        # the tracked fingers' kinematics compiled (one numba call per sample: poses, twists, covariance), or None:
        # the hand's own (numpy kernels selected, or a model the compiled kinematics does not read)
        ck = hand.compiled_kinematics() if compiled() else None
        self._ck = None if ck is None else (ck if isinstance(self._rows, slice) else ck.select(self._rows))
        self._buffers: tuple = ()  # one sample's kinematics (R, p, V, cov): the compiled sampler's arrays, see _fast_path
        self._fast = None  # (kinematics into _buffers, joint-vector shape, the compiled cycle), see _fast_path

    # ---- public ------------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.scene.n

    @property
    def kinematics_compiled(self) -> bool:
        """Whether the per-sample kinematics run compiled (:meth:`kincontact.hands.base.Hand.compiled_kinematics`)."""
        return self._ck is not None

    def update(self, t: float, q, qd=None) -> Estimate | None:
        """Add the joint sample at time ``t`` (s): angles ``q (nq,)`` in ``hand.joint_names`` order (rad, m), and
        optionally the velocities ``qd (nq,)``. Returns the newest estimate this sample completes (None while
        warming up); with derived velocities that is the previous sample's (``est.t``)."""
        est = self._update_fast(t, q, qd)
        if est is not None:
            return est
        hand = self.hand
        t = float(t)
        if not np.isfinite(t):
            raise InputError(f"Tracker.update: t must be finite, got {t}")
        if self._t_last is not None and not t > self._t_last:
            raise InputError(f"Tracker.update: time must increase (got {t} after {self._t_last})")
        q = _joint_vector(q, "q", hand.nq)
        derived = qd is None
        if self._derived is None:
            self._derived = derived
        elif derived != self._derived:
            raise InputError("Tracker.update: give qd with every sample or with none")
        if not derived:
            qd = _joint_vector(qd, "qd", hand.nq)
        self._t_last = t
        self._raw.append((t, q, qd))
        if derived:
            ready = self._differentiate(t, q)
        else:
            ready = [(t, q, qd)]
        return self._feed(ready)

    def finish(self) -> Estimate | None:
        """End of the stream: the estimates still owed (derived velocities: the last sample's, by a one-sided
        difference; a stream shorter than the warm-up: all of them). Returns the newest."""
        ready = []
        if self._derived and self._pending:
            if self._prev3 is None:
                raise InputError("Tracker.finish: at least 3 samples are needed to derive velocities")
            (t0, q0, _), (t1, q1, _), (t2, q2, _) = self._prev3, self._pending[-2], self._pending[-1]
            ready.append((t2, q2, _last_derivative(t0, t1, t2, q0, q1, q2)))
            self._pending.clear()
        est = self._feed(ready)
        if self.observer is None and self._warm:
            est = self._start()
        return est

    def result(self) -> ObserverResult:
        """Every kept estimate as one :class:`~kincontact.result.ObserverResult` (the batch call's layout): the
        control loop's estimates as they were, without the undetermined marking that :func:`kincontact.observe`
        adds over its result (:func:`kincontact.convexity.mark_undetermined`)."""
        if not self.estimates:
            raise InputError("Tracker.result: no estimates yet")
        init = self._init or InitInfo()
        if self.noise is not None:
            init.noise = self.noise.describe()
        return ObserverResult.from_estimates(self.scene.finger_names, self.estimates, np.array(self.cycle_time), init)

    # ---- pieces ------------------------------------------------------------------------------------
    def _update_fast(self, t, q, qd) -> Estimate | None:
        """:meth:`update` in the steady state of a stream with measured velocities, compiled kinematics and the
        compiled cycle: the sample's checks happen in the kinematics kernel, then the cycle; two compiled calls
        and nothing else per sample. None when this sample takes the general path (anything else, a noise update
        due, or a value to refuse)."""
        fast = self._fast
        if fast is None:
            fast = self._fast_path()
            if fast is None:
                return None
        if (self._derived is not False or type(q) is not np.ndarray or type(qd) is not np.ndarray or q.dtype is not _F64
                or qd.dtype is not _F64 or q.shape != fast[1] or qd.shape != fast[1]
                or (not self._fixed_noise and self._since_noise + 1 >= self.options.noise_every)):
            return None
        t = float(t)
        if not (t > self._t_last) or not math.isfinite(t):  # pyright: ignore[reportOperatorIssue]  # set once the observer runs
            return None
        t0 = time.perf_counter()
        noise = self._noise_now
        if self._vars[0] is not noise:  # the variances of the current noise model, squared once
            assert noise is not None  # set by _start
            self._vars = (noise, noise.qd_var, noise.q_var if self.options.angle_noise else None)
        # the compiled cycle copies what it keeps of a sample, so the sample's arrays are reused
        if not fast[0](q, qd, self._vars[1], self._vars[2]):
            return None
        self._t_last = t
        if not self._fixed_noise:  # the online noise estimate's window (a given noise never reads it)
            self._raw.append((t, q, qd))
            self._since_noise += 1
        est = fast[2](t, *self._buffers)
        if self.keep:
            self.estimates.append(est)
            self.cycle_time.append(time.perf_counter() - t0)
        if not self._fixed_noise:
            self.noise = self._noise_now
        return est

    def _fast_path(self):
        """``(kinematics into the sample buffers, joint-vector shape, the observer's compiled cycle on them)`` once the
        observer runs compiled and the kinematics are compiled, else None (kept None until then)."""
        obs, ck = self.observer, self._ck
        if ck is None or obs is None or not obs.is_compiled:
            return None
        step, self._buffers = ck.sampler()
        self._fast = (step, (self.hand.nq,), obs.update_arrays)
        return self._fast

    def _differentiate(self, t: float, q: np.ndarray) -> list:
        """The samples whose derivative the new sample completes (np.gradient's formulas, edge order 2)."""
        self._pending.append((t, q, None))
        P = self._pending
        if len(P) < 3:
            return []
        out = []
        if not self._first_done:  # the first sample: one-sided
            (t0, q0, _), (t1, q1, _), (t2, q2, _) = P
            out.append((t0, q0, _first_derivative(t0, t1, t2, q0, q1, q2)))
            self._first_done = True
        (t0, q0, _), (t1, q1, _), (t2, q2, _) = P[-3], P[-2], P[-1]
        out.append((t1, q1, _central_derivative(t0, t1, t2, q0, q1, q2)))
        self._prev3 = P[-3]
        while len(P) > 2:
            P.popleft()
        return out

    def _feed(self, ready: list) -> Estimate | None:
        if self.observer is None:
            self._warm.extend(ready)
            need = self.u0 is None or not self._fixed_noise
            if self._warm and (not need or len(self._warm) >= self.options.warmup):
                return self._start()
            return None
        est = None
        for sample in ready:
            est = self._step(*sample)
        return est

    def _estimate_noise(self) -> JointNoise:
        opt = self.options
        if self._fixed_noise:  # given (self.noise also holds the last estimate, which is re-estimated here)
            assert self.noise is not None
            return self.noise
        raw = list(self._raw)
        nq = self.hand.nq
        t = np.array([r[0] for r in raw])
        q = np.array([r[1] for r in raw]).reshape(len(raw), nq)
        if self._derived:
            qd = np.asarray(np.gradient(q, t, axis=0, edge_order=2)) if len(raw) >= 3 else np.zeros_like(q)
        else:
            qd = np.array([r[2] for r in raw])
        return estimate_joint_noise(t, q, qd, derived=bool(self._derived), joint_noise=opt.joint_noise, velocity_noise=opt.velocity_noise)

    def _start(self) -> Estimate | None:
        """Noise (if estimated) and start (if no u0) from the buffered samples, then process them."""
        opt = self.options
        noise = self._estimate_noise()
        self._noise_now = noise
        warm, self._warm = self._warm, []
        fl = [self.fingertips(s[1], s[2], noise) for s in warm]
        P0 = None
        if self.u0 is None:
            R = np.array([f[0] for f in fl])
            p = np.array([f[1] for f in fl])
            V = np.array([f[2] for f in fl])
            C = np.array([f[3] for f in fl])
            log = FingertipLog(np.array([s[0] for s in warm]), p, R, V[..., :3], V[..., 3:], self.scene.finger_names, C)
            u0, P0, info = cold_start(log, self.scene, opt.observer.init_window, opt.observer.prior_std)
            self._init = InitInfo.from_dict(info)
        else:
            u0 = self.u0
            self._init = InitInfo(how="the given u0", u=np.asarray(u0, dtype=float))
        self.observer = Observer(self.scene, u0, options=opt.observer, P0=P0)
        est = None
        for s, f in zip(warm, fl):
            est = self._cycle(s[0], *f)
        return est

    def fingertips(self, q: np.ndarray, qd: np.ndarray, noise: JointNoise):
        """Tip rotations ``(n, 3, 3)`` world ← tip, positions ``(n, 3)`` m, ``LOCAL_WORLD_ALIGNED`` twists ``(n, 6)`` and
        their covariance ``(n, 6, 6)`` of the tracked fingers for joint angles ``q`` and velocities ``qd (nq,)``
        under ``noise`` (the rows of :meth:`kincontact.hands.base.Hand.fingertip_log` for this sample)."""
        hand, rows = self.hand, self._rows
        if self._ck is not None:
            q, qd = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qd, dtype=float)
            out = self._ck.sample(q, qd, noise.qd_var, noise.q_var if self.options.angle_noise else None)
            if out is not None:
                return out
        if self.options.angle_noise:  # one pass: analytic where the backend has it (Pinocchio), else differences
            R, p, J, K = hand.kinematics_with_derivatives(q, qd)
        else:
            R, p, J = hand.kinematics(q)
            K = None
        # Hand.fingertip_log's formulas for one sample, as matrix products (the same numbers to round-off)
        R, p, J = R[rows], p[rows], J[rows]
        V = J @ qd
        cov = (J * noise.qd_var) @ np.swapaxes(J, -1, -2)
        if K is not None:
            K = K[rows]
            cov += (K * noise.q_var) @ np.swapaxes(K, -1, -2)
        return np.ascontiguousarray(R), np.ascontiguousarray(p), V, cov

    def _step(self, t: float, q: np.ndarray, qd: np.ndarray) -> Estimate:
        if not self._fixed_noise:
            self._since_noise += 1
            if self._since_noise >= self.options.noise_every:
                self._noise_now = self._estimate_noise()
                self._since_noise = 0
        t0 = time.perf_counter()
        assert self._noise_now is not None  # set by _start
        R, p, V, cov = self.fingertips(q, qd, self._noise_now)
        return self._cycle(t, R, p, V, cov, t0)

    def _cycle(self, t, R, p, V, cov, t0=None) -> Estimate:
        t0 = time.perf_counter() if t0 is None else t0
        assert self.observer is not None
        est = self.observer.update(t, R, p, V, cov, check=False)
        if self.keep:
            self.estimates.append(est)
            self.cycle_time.append(time.perf_counter() - t0)
        self.noise = self.noise if self._fixed_noise else self._noise_now
        return est


def _joint_vector(x, name: str, nq: int) -> np.ndarray:
    """``x`` as a checked float array ``(nq,)``: a float64 vector of plausible finite values passes with two
    reductions (the per-sample path), anything else through the full check with its error messages."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == (nq,) and float(np.abs(x).max()) < MAX_MAGNITUDE:
        return x
    return as_array(x, name, (nq,))


def _central_derivative(t0, t1, t2, q0, q1, q2):
    """np.gradient's interior formula (non-uniform spacing) at the middle sample."""
    dx1, dx2 = t1 - t0, t2 - t1
    a = -(dx2) / (dx1 * (dx1 + dx2))
    b = (dx2 - dx1) / (dx1 * dx2)
    c = dx1 / (dx2 * (dx1 + dx2))
    return a * q0 + b * q1 + c * q2


def _first_derivative(t0, t1, t2, q0, q1, q2):
    """np.gradient's second-order edge formula at the first sample."""
    dx1, dx2 = t1 - t0, t2 - t1
    a = -(2.0 * dx1 + dx2) / (dx1 * (dx1 + dx2))
    b = (dx1 + dx2) / (dx1 * dx2)
    c = -dx1 / (dx2 * (dx1 + dx2))
    return a * q0 + b * q1 + c * q2


def _last_derivative(t0, t1, t2, q0, q1, q2):
    """np.gradient's second-order edge formula at the last sample."""
    dx1, dx2 = t1 - t0, t2 - t1
    a = dx2 / (dx1 * (dx1 + dx2))
    b = -(dx2 + dx1) / (dx1 * dx2)
    c = (2.0 * dx2 + dx1) / (dx2 * (dx1 + dx2))
    return a * q0 + b * q1 + c * q2
