"""One Levenberg–Marquardt solver for every estimator (batch identification, observer, window).

Minimises ``f(x) = ½ |r(x)|²`` (plus an optional Gaussian prior) over ``x`` in a vector space or on a
manifold. The caller gives either the residual and its Jacobian (``form="residual"``: ``fun(x) -> (r, J)``)
or the Gauss–Newton normal equations directly (``form="normal"``: ``fun(x) -> (f, g, H)`` with ``g = Jᵀr``
the gradient and ``H = JᵀJ`` its Gauss–Newton Hessian), which is how estimators that assemble many
small blocks per sample hand them over without ever forming ``J``. Steps ``δ`` live in the tangent space:
``x ← retract(x, δ)`` (default ``x + δ``), and ``J``, ``g``, ``H`` are derivatives with respect to ``δ`` at
``δ = 0`` (contact parameters live on surfaces, ray directions on the unit sphere).

Each iteration solves ``(H + λ d I) δ = −g`` once (``d`` the mean diagonal of ``H``, so that ``λ`` is
dimensionless), caps the step (:attr:`LMOptions.max_step`) and evaluates the trial point once. The
damping follows Nielsen's gain-ratio rule (H. B. Nielsen, *Damping parameter in Marquardt's method*,
IMM-REP-1999-05): with ``ρ`` the actual over the predicted decrease, an accepted step multiplies ``λ`` by
``max(1/3, 1 − (2ρ − 1)³)``, a rejected one by ``ν`` (which doubles on every consecutive rejection). A step
is accepted only if it decreases the cost; at the round-off level of the cost (relative change within
``64 ε``) a step is accepted when it halves the gradient instead, so that noise-free fits can still
reach a zero gradient. No step ever increases the cost by more than that round-off margin.

The loop follows the structure of MuJoCo's ``mujoco.minimize`` (a status, a per-iteration log, the
termination settings in one place); the damping rule and the normal-equation form are this module's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable, Literal

import numpy as np
from scipy.linalg.lapack import dposv as _dposv  # pyright: ignore[reportAttributeAccessIssue]  # generated LAPACK wrappers: no stubs

from ._validate import check_options
from .errors import InputError

__all__ = ["Status", "STATUS_MESSAGES", "LMOptions", "IterLog", "Prior", "LMResult", "minimize"]

_EPS = np.finfo(float).eps
_TINY = np.finfo(float).tiny


class Status(str, Enum):
    """Why :func:`minimize` stopped (the string values are what result files store)."""

    STEP_TOL = "step_tol"
    COST_TOL = "cost_tol"
    GRAD_TOL = "grad_tol"
    ZERO_COST = "zero_cost"
    MAX_ITER = "max_iter"
    NO_IMPROVEMENT = "no_improvement"
    DAMPING_OVERFLOW = "damping_overflow"
    NON_FINITE = "non_finite"

    @property
    def converged(self) -> bool:
        """Whether the status is one of the convergence tests (step, cost, gradient, exact fit)."""
        return self in (Status.STEP_TOL, Status.COST_TOL, Status.GRAD_TOL, Status.ZERO_COST)


STATUS_MESSAGES = {
    Status.STEP_TOL: "converged: the step fell below step_tol",
    Status.COST_TOL: "converged: the relative decrease of the cost fell below cost_tol",
    Status.GRAD_TOL: "converged: the gradient fell below grad_tol",
    Status.ZERO_COST: "converged: the data are fitted exactly (cost at round-off level)",
    Status.MAX_ITER: "stopped: maximum number of iterations reached before convergence",
    Status.NO_IMPROVEMENT: (
        "stopped: no step below step_tol decreases the cost (a minimum at round-off level, or derivatives that do not match the cost)"
    ),
    Status.DAMPING_OVERFLOW: "stopped: the damping exceeded max_damping without a step that decreases the cost",
    Status.NON_FINITE: "stopped: the cost or its derivatives are not finite at the starting point",
}


@dataclass(frozen=True)
class LMOptions:
    """Termination and damping settings of :func:`minimize`. Relative tolerances refer to the caller's
    ``scale`` (typically the cost of an uninformative model, e.g. half the data energy; default ``f(x0)``)."""

    max_iter: int = 100
    """Maximum number of iterations (one linear solve and one trial evaluation each)."""
    step_tol: float = 1e-12
    """Converged when an accepted step's largest block norm (see ``minimize(block=)``) is below this."""
    cost_tol: float = 1e-14
    """Converged when an accepted step decreases the cost by less than this fraction of the cost."""
    grad_tol: float = 1e-14
    """Converged when the gradient norm is below this times ``scale``."""
    zero_cost_rtol: float = 1e-26
    """Converged (exact fit) when the cost is below this times ``scale``."""
    max_step: float | None = None
    """Largest block norm of a step (a trust cap, e.g. radians of a direction); None: no cap."""
    damping_init: float = 1e-3
    """Initial damping ``λ`` (relative to the mean diagonal of ``H``)."""
    max_damping: float = 1e16
    """Stop (:attr:`Status.DAMPING_OVERFLOW`) when ``λ`` exceeds this."""
    model_tol: float = 0.0
    """Converged (:attr:`Status.COST_TOL`) without trying the next step when, after an accepted step whose gain ratio
    was near one (the quadratic model is trusted), the model predicts a decrease below this fraction of the cost (a
    step that would pass ``cost_tol`` anyway, saving its evaluation); 0 disables."""

    def __post_init__(self):
        check_options(self, nonnegative=("step_tol", "cost_tol", "grad_tol", "zero_cost_rtol", "model_tol"))


@dataclass(frozen=True)
class IterLog:
    """One iteration of :func:`minimize`: the state before the step and what happened to the trial."""

    iteration: int
    """Iteration number (0-based)."""
    cost: float
    """Cost at the current point, before the step."""
    grad_norm: float
    """Gradient norm at the current point."""
    step_norm: float
    """Largest block norm of the (capped) step tried."""
    damping: float
    """Damping ``λ`` used for the step (relative to the mean diagonal of ``H``)."""
    accepted: bool
    """Whether the trial point became the current point."""
    gain: float
    """Actual over predicted cost decrease (the gain ratio ``ρ``; NaN for a non-finite trial)."""


@dataclass(frozen=True)
class Prior:
    """A Gaussian prior ``½ |x ⊖ mean|²_information`` added to the cost.

    ``local(x) -> (e, D)``: the tangent coordinates ``e`` of ``x`` relative to ``mean`` and their derivative
    ``D`` with respect to the step at ``x``; default ``(x − mean, I)`` (vector spaces). With a ``retract``
    other than ``+``, pass a ``local`` that matches it.
    """

    mean: np.ndarray
    information: np.ndarray
    local: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None

    def terms(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """``(f, g, H)`` of the prior at ``x`` (Gauss–Newton, in the step coordinates)."""
        if self.local is None:
            e = np.ravel(x) - np.ravel(self.mean)
            Ie = self.information @ e
            return 0.5 * float(e @ Ie), Ie, np.asarray(self.information, dtype=float)
        e, D = self.local(x)
        IeD = self.information @ D
        return 0.5 * float(e @ self.information @ e), D.T @ (self.information @ e), D.T @ IeD


@dataclass(frozen=True)
class LMResult:
    """Result of :func:`minimize`: the last accepted point and its normal equations."""

    x: np.ndarray
    cost: float
    """``f(x)`` (with the prior)."""
    status: Status
    iterations: int
    gradient: np.ndarray
    """``g`` at ``x``."""
    hessian: np.ndarray
    """Gauss–Newton ``H`` at ``x`` (``JᵀJ`` + the prior's information): the inverse is the covariance scale."""
    log: tuple[IterLog, ...] = field(default=())
    evaluations: int = 0
    """Number of calls of ``fun`` (and of ``cost``, see :func:`minimize`)."""

    @property
    def message(self) -> str:
        return STATUS_MESSAGES[self.status]

    @property
    def costs(self) -> np.ndarray:
        """The cost before every iteration and at the end ``(iterations + 1,)``."""
        return np.array([it.cost for it in self.log] + [self.cost])


def _normal(fun, form: str, prior: Prior | None, x):
    """``(f, g, H)`` of ``fun`` at ``x`` in either form, with the prior added."""
    if form == "residual":
        r, J = fun(x)
        r, J = np.ravel(r), np.asarray(J, dtype=float)
        J = J.reshape(r.size, -1)
        f, g, H = 0.5 * float(r @ r), J.T @ r, J.T @ J
    else:
        f, g, H = fun(x)
        f, g, H = float(f), np.asarray(g, dtype=float).ravel(), np.asarray(H, dtype=float)
    if prior is not None:
        fp, gp, Hp = prior.terms(x)
        f, g, H = f + fp, g + gp, H + Hp
    return f, g, H


def _add(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    return x + d.reshape(x.shape)


def _finite(f, g, H) -> bool:
    # a sum is finite only if every term is (or the sum overflows: values near 1e308 count as not finite)
    return math.isfinite(f) and math.isfinite(float(g.sum())) and math.isfinite(float(H.sum()))


def _block_norm(step: np.ndarray, block: int) -> float:
    """The largest 2-norm over consecutive blocks of ``block`` coordinates of ``step`` (the max-norm for 1); a Python
    loop over the few coordinates, cheaper than numpy's reductions at these sizes."""
    st = step.tolist()
    if block == 1:
        return max(max(st), -min(st))
    if block == 2:
        sq = [v * v for v in st]
        return math.sqrt(max(map(float.__add__, sq[0::2], sq[1::2])))
    return math.sqrt(max(sum(v * v for v in st[b : b + block]) for b in range(0, len(st), block)))


def minimize(
    fun: Callable,
    x0,
    *,
    form: Literal["residual", "normal"] = "residual",
    retract: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    prior: Prior | None = None,
    options: LMOptions | None = None,
    scale: float | None = None,
    block: int = 1,
    cost: Callable[[np.ndarray], float] | None = None,
) -> LMResult:
    """Levenberg–Marquardt from ``x0`` (module docstring).

    ``fun(x)`` returns ``(r, J)`` (``form="residual"``; ``J (len(r), k)``) or ``(f, g (k,), H (k, k))``
    (``form="normal"``; ``f = ½ |r|²``, ``g = Jᵀr``, ``H = JᵀJ``), derivatives with respect to the step ``δ
    (k,)`` of ``retract(x, δ)`` (default ``x + δ``, then ``k = x.size``). A trial point whose cost is not
    finite is rejected like one that does not decrease the cost. ``scale``: the cost the relative
    tolerances refer to (default ``f(x0)``); ``block``: the step is measured (``step_tol``, ``max_step``) by
    its largest 2-norm over consecutive blocks of this many coordinates (e.g. 2 for a tangent step per
    contact). ``cost``: the cost ``f(x)`` alone (without the prior), cheaper than ``fun``, for the last trial that
    ``max_iter`` allows, whose derivatives nothing would use: that trial is accepted if it lowers the cost (the
    round-off tie rule needs its gradient) and the result's ``gradient`` and ``hessian`` are then those of the point
    the trial started from. Returns an :class:`LMResult`; a non-finite start gives
    :attr:`Status.NON_FINITE` at ``x0``.
    """
    opt = options or LMOptions()
    if form not in ("residual", "normal"):
        raise InputError(f"minimize: form must be 'residual' or 'normal', got {form!r}")
    if not callable(fun) or (retract is not None and not callable(retract)):
        raise InputError("minimize: fun (and retract, if given) must be callable")
    try:
        x = np.array(x0, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"minimize: x0 must be an array of numbers, got {type(x0).__name__}") from None
    if not np.all(np.isfinite(x)):
        raise InputError("minimize: x0 contains non-finite values")
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise InputError(f"minimize: block must be an integer >= 1, got {block!r}")
    step_to = retract if retract is not None else _add
    f, g, H = _normal(fun, form, prior, x)
    evals = 1
    k = g.size
    if H.shape != (k, k) or k % block:
        raise InputError(f"minimize: expected g (k,) and H (k, k) with k a multiple of block={block}, got {g.shape} and {H.shape}")
    if not _finite(f, g, H):
        return LMResult(x, f, Status.NON_FINITE, 0, g, H, (), evals)
    ref = max(float(scale) if scale is not None else f, _TINY)
    log: list[IterLog] = []
    lam, nu = opt.damping_init, 2.0
    status = Status.MAX_ITER
    gnorm = float(np.sqrt(g @ g))
    if f <= opt.zero_cost_rtol * ref:
        return LMResult(x, f, Status.ZERO_COST, 0, g, H, (), evals)
    if gnorm <= opt.grad_tol * ref:
        return LMResult(x, f, Status.GRAD_TOL, 0, g, H, (), evals)
    eye = np.eye(k)
    trusted = False
    for it in range(opt.max_iter):
        d = max(float(H.trace()) / k, _TINY)
        M = H + (lam * d) * eye
        _, sol, info = _dposv(M, g)  # Cholesky (M is positive definite for λ > 0): LAPACK directly, little overhead
        if info == 0:
            step = -sol
        else:  # not numerically positive definite: a general solve, or the pseudo-inverse
            try:
                step = -np.linalg.solve(M, g)
            except np.linalg.LinAlgError:
                step = -np.linalg.pinv(M) @ g
        snorm = _block_norm(step, block)
        if opt.max_step is not None and snorm > opt.max_step:
            step *= opt.max_step / snorm
            snorm = opt.max_step
        pred = -(float(g @ step) + 0.5 * float(step @ (H @ step)))
        if trusted and pred < opt.model_tol * f:
            status = Status.COST_TOL
            break
        x_try = step_to(x, step)
        if cost is not None and it == opt.max_iter - 1:  # the last trial: its derivatives would not be used
            f_try = float(cost(x_try)) + (prior.terms(x_try)[0] if prior is not None else 0.0)
            g_try, H_try = g, H
            finite = math.isfinite(f_try)
            ok = finite and f_try < f
        else:
            f_try, g_try, H_try = _normal(fun, form, prior, x_try)
            finite = _finite(f_try, g_try, H_try)
            ok = finite and (f_try < f or (f_try <= f * (1 + 64 * _EPS) and math.sqrt(float(g_try @ g_try)) < 0.5 * gnorm))
        evals += 1
        gain = (f - f_try) / max(pred, 1e-300) if finite else float("nan")
        log.append(IterLog(it, f, gnorm, snorm, lam, bool(ok), float(gain)))
        trusted = bool(ok) and 0.5 <= gain <= 1.5
        if ok:
            rel = abs(f - f_try) / max(f, 1e-300)
            x, f, g, H = x_try, f_try, g_try, H_try
            gnorm = math.sqrt(float(g @ g))
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * min(gain, 2.0) - 1.0) ** 3)
            nu = 2.0
            if f <= opt.zero_cost_rtol * ref:
                status = Status.ZERO_COST
            elif snorm < opt.step_tol:
                status = Status.STEP_TOL
            elif rel < opt.cost_tol:
                status = Status.COST_TOL
            elif gnorm < opt.grad_tol * ref:
                status = Status.GRAD_TOL
        else:
            lam *= nu
            nu *= 2.0
            if snorm < opt.step_tol:
                status = Status.NO_IMPROVEMENT
            elif lam > opt.max_damping:
                status = Status.DAMPING_OVERFLOW
        if status is not Status.MAX_ITER:
            break
    iterations = len(log)
    return LMResult(x, f, status, iterations, g, H, tuple(log), evals)
