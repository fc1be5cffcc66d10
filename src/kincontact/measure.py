"""The inconsistency measure (paper eqs. 6–8) and its derivatives: the numerical kernel.

For sample ``j`` and finger ``i`` the measured fingertip twist ``V_ij`` (``LOCAL_WORLD_ALIGNED`` at the
tip origin) must equal the object twist carried to that tip origin, minus an allowed relative twist:

    V_ij = X_ij V_oj − Ψ_i(s_i; R_ij) w_ij

``V_oj`` is the object twist (world axes, linear part at the centroid of the tip origins), ``X_ij`` the
change of reference point, ``Ψ_i`` the contact type's free basis (:func:`kincontact.contact.free_basis`)
at the contact ``p_tip = f_i(s_i)``, ``w_ij`` the free contact-velocity components. With whitening
``W_ij`` (``W^T W = C^{-1}``, the measurement covariance) the inconsistency of an estimate ``s`` is

    L(s) = Σ_j min_{V_oj, w_j} Σ_i |W_ij (V_ij − X_ij V_oj + Ψ_ij w_ij)|²

i.e. the squared norm of the part of the stacked measurement outside the range of the stacked contact
Jacobian (eq. 7), in the metric of the covariance. This is the paper's eq. 8 with the object twist kept
as an unknown instead of closing loops over a reference finger, which makes it independent of the finger
order (the loop form is the same space with another metric). The per-finger projections have full rank by
construction; the object-twist step is the one that is rank-deficient by structure (two fingers with
rolling and twist cannot see a rotation about the line through both contacts), and is solved with a
symmetric eigendecomposition that drops null directions (rank-revealing).

The kernel is vectorised over a batch of estimates ``G`` and the ``m`` samples; its inputs and outputs are
plain arrays. :func:`evaluate` runs its compiled twin (:mod:`kincontact.kernels`, numba) by default and the
numpy code here, the reference, with ``KINCONTACT_KERNELS=numpy``; both agree to round-off.
Derivatives are taken with respect to tangent steps ``δ_i ∈ R²`` of the ray directions on the unit sphere
(``s_i ← normalise(s_i + E_i δ_i)``, ``E_i = tangent_basis(s_i)``), which has no pole.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._linalg import EYE3, EYE6, cross, inv_small
from ._linalg import normalize as _normalize
from ._validate import check_rotations
from .contact import ContactType, free_basis_and_tangent, skew
from .errors import InputError
from .logs import FingertipLog
from .scene import Scene
from .surfaces import tangent_basis

try:  # numba is a core dependency; without it (a broken install) the numpy reference is used, with a warning
    from .kernels import backend, evaluate_kernel, pinv_sym_kernel, scene_codes

    _HAVE_KERNELS, _KERNEL_IMPORT_ERROR = True, ""
except ModuleNotFoundError as _exc:  # pragma: no cover - exercised only on installs without numba
    if _exc.name not in ("numba", "llvmlite"):
        raise
    _HAVE_KERNELS, _KERNEL_IMPORT_ERROR = False, str(_exc)

__all__ = ["Problem", "Evaluation", "evaluate", "retract", "whitening", "relative_twists", "pinv_sym", "RANK_RTOL", "COV_FLOOR"]

#: eigenvalues of the object-twist normal matrix below this fraction of the largest are treated as null
RANK_RTOL = 1e-11
#: the default object-twist solve inverts ``H + ε I`` with ``ε`` this fraction of the mean eigenvalue of ``H``
SHIFT_RTOL = 1e-13
#: measurement covariances are floored at this fraction of their largest eigenvalue (default weighting)
COV_FLOOR = 1e-4



def retract(s: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Step unit directions ``s (..., n, 3)`` by tangent coordinates ``delta (..., n, 2)`` on the unit sphere."""
    E = tangent_basis(s)
    return _normalize(s + np.einsum("...ia,...a->...i", E, delta))


@dataclass(frozen=True)
class Problem:
    """Data of one identification problem, preprocessed for :func:`evaluate`.

    ``R (m, n, 3, 3)`` world ← tip, ``r (m, n, 3)`` tip origins relative to the per-sample centroid
    ``centroid (m, 3)``, ``z (m, n, 6)`` whitened measured twists, ``W (m, n, 6, 6)`` whitening,
    ``A (m, n, 6, 6)`` whitened change of reference point ``W X``.
    """

    scene: Scene
    R: np.ndarray
    r: np.ndarray
    centroid: np.ndarray
    z: np.ndarray
    W: np.ndarray
    A: np.ndarray
    energy: float
    mask: np.ndarray | None = None
    """Optional ``(m, n)`` weights in {0, 1}: fingers with 0 are left out of that sample."""

    @property
    def m(self) -> int:
        return self.R.shape[0]

    @property
    def groups(self) -> list[tuple[ContactType, list[int]]]:
        """Fingers grouped by contact type: ``[(type, [finger indices]), ...]``."""
        out: dict[ContactType, list[int]] = {}
        for i, ct in enumerate(self.scene.contact_types):
            out.setdefault(ct, []).append(i)
        return list(out.items())

    @property
    def n(self) -> int:
        return self.R.shape[1]

    @classmethod
    def from_log(cls, log: FingertipLog, scene: Scene) -> "Problem":
        """Build from a fingertip log (twists ``LOCAL_WORLD_ALIGNED``) whose fingers match the scene in order."""
        if log.n != scene.n:
            raise InputError(f"finger count mismatch: the log has {log.n} fingers, the scene {scene.n}")
        return cls.from_arrays(log.tip_rot, log.tip_pos, log.twists, scene, log.twist_cov, check=False)  # validated by the log

    @classmethod
    def from_arrays(cls, R, p, twists, scene: Scene, twist_cov=None, *, check: bool = True) -> "Problem":
        """Build from ``R (m,n,3,3)``, ``p (m,n,3)`` and ``LOCAL_WORLD_ALIGNED`` tip twists ``(m,n,6)``.

        ``twist_cov`` is an optional measurement covariance ``(m,n,6,6)`` of the twists; the default is
        ``diag(L² I, I)`` with ``L = scene.L`` (see ``docs/conventions.md``).
        """
        R = np.asarray(R, dtype=float)
        p = np.asarray(p, dtype=float)
        V = np.asarray(twists, dtype=float)
        if R.ndim != 4 or R.shape[2:] != (3, 3) or p.shape != R.shape[:3] or V.shape != R.shape[:2] + (6,):
            raise InputError(f"expected R (m,n,3,3), p (m,n,3), twists (m,n,6); got {R.shape}, {p.shape}, {V.shape}")
        m, n = R.shape[:2]
        if n != scene.n:
            raise InputError(f"finger count mismatch: the data have {n} fingers, the scene {scene.n}")
        if check:
            for name, a in (("tip_rot", R), ("tip_pos", p), ("twists", V)):
                if not np.all(np.isfinite(a)):
                    raise InputError(f"{name}: contains non-finite values")
            check_rotations(R, "tip_rot")
        W = whitening(scene, m, n, twist_cov)
        return cls.build(scene, R, p, V, W)

    @classmethod
    def build(cls, scene: Scene, R, p, V, W, mask=None) -> "Problem":
        """Assemble from checked arrays and a whitening ``W (m, n, 6, 6)`` (the lean path, no checks)."""
        centroid = p.mean(axis=1)
        r = p - centroid[:, None, :]
        X = np.zeros(r.shape[:2] + (6, 6))
        X[..., :3, :3] = EYE3
        X[..., 3:, 3:] = EYE3
        X[..., :3, 3:] = -skew(r)
        A = W @ X
        z = (W @ V[..., None])[..., 0]
        return cls(scene, R, r, centroid, z, W, A, float(np.sum(z**2)), mask)


    @cached_property
    def kernel_arrays(self) -> tuple:
        """The problem's arrays in the compiled kernel's fixed layout (float64/int64, C-contiguous), built once.

        ``((R, A, W, z, mask, contact codes, surface kinds, surface parameters), fingers whose surface the
        kernel does not evaluate, free components per finger)``; the mask is ones when there is none. A
        Problem is immutable, so this is computed on first use and kept.
        """
        m, n = self.m, self.n
        f = np.ascontiguousarray
        # a writable copy: the view of a mask already (m, n) float64 is read-only, a second argument type that
        # numba would compile the kernels for once more
        mask = np.ones((m, n)) if self.mask is None else np.array(np.broadcast_to(self.mask, (m, n)), dtype=float)
        ct, kind, par, todo, n_free = scene_codes(tuple(self.scene.surfaces), tuple(self.scene.contact_types))
        arrays = (f(self.R, dtype=float), f(self.A, dtype=float), f(self.W, dtype=float), f(self.z, dtype=float), mask, ct, kind, par)
        return arrays, todo, n_free

    def weighted(self, mask=None, weight=None) -> "Problem":
        """The problem with fingers left out (``mask (m, n)`` in {0, 1}) and/or the fingers' equations weighted
        by ``weight (m, n)`` > 0 (the whitening scaled by √weight: the covariance inflated by 1/weight)."""
        z, W, A = self.z, self.W, self.A
        if weight is not None:
            sw = np.sqrt(np.asarray(weight, dtype=float))[..., None]
            z, W, A = z * sw, W * sw[..., None], A * sw[..., None]
        return Problem(self.scene, self.R, self.r, self.centroid, z, W, A, self.energy, self.mask if mask is None else mask)

    def subset(self, idx) -> "Problem":
        """The problem restricted to some samples."""
        z = self.z[idx]
        mask = None if self.mask is None else self.mask[idx]
        return Problem(self.scene, self.R[idx], self.r[idx], self.centroid[idx], z, self.W[idx], self.A[idx], float(np.sum(z**2)), mask)


_DIAGONAL = np.arange(6)
_OFF_DIAGONAL = np.nonzero(~np.eye(6, dtype=bool))


def whitening(scene: Scene, m: int, n: int, twist_cov=None) -> np.ndarray:
    """Whitening ``W (m, n, 6, 6)`` with ``W^T W = C^{-1}`` for twist covariances ``C`` (``LOCAL_WORLD_ALIGNED``).

    Default ``C = diag(L² I, I)``. A given covariance is floored by ``COV_FLOOR`` of its largest
    eigenvalue in that metric, since a finger with fewer than six joints has a singular twist covariance.
    """
    D = np.concatenate([np.full(3, scene.L), np.ones(3)])
    if twist_cov is None:
        return np.broadcast_to(np.diag(1.0 / D), (m, n, 6, 6))
    tc = np.asarray(twist_cov, dtype=float)
    C = np.broadcast_to(tc, (m, n, 6, 6))
    if tc.shape[-2:] == (6, 6) and not np.any(tc[..., _OFF_DIAGONAL[0], _OFF_DIAGONAL[1]]):
        # diagonal covariances (a common noise model): the general path's numbers, without LAPACK or 6x6 temporaries
        dg = np.einsum("...ii->...i", C) / D / D
        v = dg + (COV_FLOOR * dg.max(axis=-1))[..., None]
        if not np.all(v > 0):
            raise InputError("twist_cov: covariance matrices must be symmetric positive semidefinite")
        W = np.zeros((m, n, 6, 6))
        W[..., _DIAGONAL, _DIAGONAL] = 1.0 / np.sqrt(v) / D
        return W
    Cn = C / D[:, None] / D[None, :]
    top = np.linalg.eigvalsh(Cn)[..., -1]
    Cn = Cn + (COV_FLOOR * top)[..., None, None] * EYE6
    try:
        Lc = np.linalg.cholesky(Cn)
    except np.linalg.LinAlgError:
        raise InputError("twist_cov: covariance matrices must be symmetric positive semidefinite") from None
    return np.linalg.inv(Lc) / D[None, :]


@dataclass
class Evaluation:
    """Result of :func:`evaluate` for a batch of ``G`` estimates (arrays have leading axes ``(G, m)``)."""

    cost: np.ndarray  # (G,)
    residual: np.ndarray  # (G, m, n, 6) whitened
    V: np.ndarray  # (G, m, 6) object twist, world axes, linear part at the centroid
    w: list  # per finger (G, m, k_i) free contact-velocity components in the basis of free_basis
    d: np.ndarray  # (G, m, n, 3) contact point minus tip origin, world axes
    normal: np.ndarray  # (G, m, n, 3) outward tip normal, world axes
    c_tip: np.ndarray  # (G, n, 3) contact point, tip coordinates
    dc_tip: np.ndarray | None  # (G, n, 3, 2) derivative of c_tip w.r.t. the tangent step (with a Jacobian)
    rank: np.ndarray | None  # (G, m) rank of the object-twist normal matrix (with exact_rank)
    Hf: np.ndarray | None = None  # (G, m, n, 6, 6) per-finger parts of the object-twist normal matrix
    gf: np.ndarray | None = None  # (G, m, n, 6) per-finger parts of its right-hand side
    cf: np.ndarray | None = None  # (G, m, n) per-finger z^T P z
    JtJ: np.ndarray | None = None  # (G, 2n, 2n)
    Jte: np.ndarray | None = None  # (G, 2n)
    J: np.ndarray | None = None  # (G, m, n, 6, 2n) Jacobian of the whitened residual (variable projection)


def _pinv_sym(H: np.ndarray, rtol: float = RANK_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Pseudo-inverse of symmetric PSD matrices ``(..., k, k)`` and their numerical ranks ``(...)``.

    Eigenvalues at or below ``rtol`` times the largest are dropped. Works for finite input of any scale
    (each matrix is scaled by a power of two, exactly, before the decomposition); raises
    :class:`InputError` for non-finite input.
    """
    H = np.asarray(H, dtype=float)
    if H.ndim < 2 or H.shape[-1] != H.shape[-2]:
        raise InputError(f"pseudo-inverse: expected square matrices (..., k, k), got shape {H.shape}")
    if not np.all(np.isfinite(H)):
        raise InputError("pseudo-inverse: the matrix contains non-finite values")
    lead, k = H.shape[:-2], H.shape[-1]
    if _use_compiled():
        Hp, rank = pinv_sym_kernel(np.ascontiguousarray(H.reshape((-1, k, k))), float(rtol))
        return Hp.reshape(H.shape), rank.reshape(lead)
    return _pinv_sym_numpy(H, rtol)


pinv_sym = _pinv_sym
"""Public name of :func:`_pinv_sym` (the consistency tests of :mod:`kincontact.presence` use it)."""


def _pinv_sym_numpy(H: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """The numpy reference of :func:`_pinv_sym` (finite ``H`` checked by the caller)."""
    big = np.max(np.abs(H), axis=(-2, -1), keepdims=True)
    e = np.frexp(np.where(big > 0, big, 1.0))[1]
    Hs = np.ldexp(0.5 * (H + np.swapaxes(H, -1, -2)), -e)  # entries in [-1, 1]: LAPACK's comfort zone
    try:
        lam, Q = np.linalg.eigh(Hs)
    except np.linalg.LinAlgError:  # pragma: no cover - not seen on scaled finite input; SVD as a safety net
        U, sv, _ = np.linalg.svd(Hs)
        lam, Q = sv[..., ::-1], U[..., ::-1]
    tol = rtol * np.maximum(lam[..., -1:], np.finfo(float).tiny)
    keep = lam > tol
    inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
    Hp = np.einsum("...ik,...k,...jk->...ij", Q, inv, Q)
    with np.errstate(over="ignore"):
        return np.ldexp(Hp, -e), keep.sum(axis=-1)


def _shifted_inverse(H: np.ndarray, rtol: float = SHIFT_RTOL) -> np.ndarray:
    """Inverse of ``H + ε I`` for symmetric PSD ``(..., 6, 6)``, ``ε = rtol · trace(H) / 6``."""
    eps = rtol * np.trace(H, axis1=-2, axis2=-1) / H.shape[-1] + np.finfo(float).tiny
    Hs = H + eps[..., None, None] * np.eye(H.shape[-1])
    return np.linalg.solve(Hs, np.broadcast_to(np.eye(H.shape[-1]), Hs.shape))


_warned = False


def _use_compiled() -> bool:
    """Whether the compiled kernels are selected (``$KINCONTACT_KERNELS``, default compiled) and available."""
    global _warned
    if not _HAVE_KERNELS:  # pragma: no cover - only on installs without numba
        if not _warned:
            warnings.warn(f"kincontact: numba unavailable ({_KERNEL_IMPORT_ERROR}); using the numpy kernels", stacklevel=3)
            _warned = True
        return False
    return backend() == "numba"


def evaluate(
    problem: Problem, s: np.ndarray, *, jacobian: bool = True, full_jacobian: bool = False, exact_rank: bool = False
) -> Evaluation:
    """Inconsistency (eq. 8 summed over samples, eq. 9's objective) at ray directions ``s (G, n, 3)``.

    With ``jacobian`` also the Gauss–Newton blocks ``J^T J (G, 2n, 2n)`` and ``J^T e (G, 2n)`` of the
    variable-projection residual (Kaufman's Jacobian; its gradient ``J^T e`` is exact). Parameter order:
    finger 0 (δ₁, δ₂), finger 1 (δ₁, δ₂), ...

    The object-twist step: with ``exact_rank`` a symmetric eigendecomposition that drops null directions
    (rank reported per sample, minimum-norm object twist); otherwise an inverse of the normal matrix shifted by
    ``SHIFT_RTOL`` times its mean eigenvalue, with one refinement step. Both give the same residual and Jacobian: a null direction
    of the normal matrix is one the residual does not depend on, and the right-hand sides have no
    component along it; only the reported object twist's null component differs.

    Runs the compiled kernel (:mod:`kincontact.kernels`) unless ``KINCONTACT_KERNELS=numpy`` selects the
    numpy reference; both give the same numbers to round-off.
    """
    if _use_compiled():
        return _evaluate_compiled(problem, s, jacobian or full_jacobian, full_jacobian, exact_rank)
    return _evaluate_numpy(problem, s, jacobian, full_jacobian, exact_rank)


_NO_GEOMETRY = (np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), np.zeros((1, 1, 3, 2)), np.zeros((1, 1, 3, 2)))


def _given_geometry(problem: Problem, s: np.ndarray, todo: np.ndarray, need_j: bool):
    """Contact point, normal and derivatives ``(G, n, 3[, 2])`` of the fingers ``todo`` whose surface the kernel
    does not evaluate itself (e.g. implicit surfaces), from the surfaces' own methods; zeros elsewhere."""
    if not todo.size:  # the kernel reads none of it
        return _NO_GEOMETRY
    G, n = s.shape[:2]
    c, nr = np.zeros((G, n, 3)), np.zeros((G, n, 3))
    dc, dn = np.zeros((G, n, 3, 2)), np.zeros((G, n, 3, 2))
    E = tangent_basis(s[:, todo]) if need_j else None
    for k, i in enumerate(todo):
        surf, si = problem.scene.surfaces[i], s[:, i]
        c[:, i] = surf.point(si)
        nr[:, i] = surf.normal(c[:, i])
        if need_j:
            dc[:, i] = surf.point_jacobian(si) @ E[:, k]
            dn[:, i] = surf.shape_operator(c[:, i]) @ dc[:, i]
    return c, nr, dc, dn


def _evaluate_compiled(problem: Problem, s, need_j: bool, full_jacobian: bool, exact_rank: bool) -> Evaluation:
    """:func:`evaluate` by the compiled kernel (same fields, same numbers to round-off)."""
    s = np.ascontiguousarray(s, dtype=float)
    if s.ndim != 3 or s.shape[1:] != (problem.n, 3):
        raise InputError(f"evaluate: expected ray directions s (G, {problem.n}, 3), got shape {s.shape}")
    arrays, todo, n_free = problem.kernel_arrays
    geo = _given_geometry(problem, s, todo, need_j)
    cost, e, V, w, d, nw, c_tip, dc_tip, rank, Hf, gf, cf, JtJ, Jte, J = evaluate_kernel(
        # the checker miscounts the star-expanded scene arrays (Problem.kernel_arrays)
        *arrays, s, *geo, need_j, full_jacobian, exact_rank, RANK_RTOL, SHIFT_RTOL  # pyright: ignore[reportCallIssue]
    )
    ws = [w[:, :, i, :k] for i, k in enumerate(n_free)]
    out = Evaluation(cost, e, V, ws, d, nw, c_tip, dc_tip if need_j else None, rank if exact_rank else None, Hf, gf, cf)
    if need_j:
        out.JtJ, out.Jte = JtJ, Jte
        if full_jacobian:
            out.J = J
    return out


def _evaluate_numpy(problem: Problem, s, jacobian: bool, full_jacobian: bool, exact_rank: bool) -> Evaluation:
    """The numpy reference of :func:`evaluate`."""
    sc = problem.scene
    s = np.asarray(s, dtype=float)
    G, n = s.shape[0], s.shape[1]
    m = problem.m
    R, A, W, z = problem.R, problem.A, problem.W, problem.z
    need_j = jacobian or full_jacobian

    c_tip = np.empty((G, n, 3))
    n_tip = np.empty((G, n, 3))
    dc_tip = np.empty((G, n, 3, 2))
    dn_tip = np.empty((G, n, 3, 2))
    E = tangent_basis(s) if need_j else None
    for i, surf in enumerate(sc.surfaces):
        si = s[:, i]
        ci = surf.point(si)
        c_tip[:, i] = ci
        n_tip[:, i] = surf.normal(ci)
        if need_j:
            dci = surf.point_jacobian(si) @ E[:, i]
            dc_tip[:, i] = dci
            dn_tip[:, i] = surf.shape_operator(ci) @ dci
    d = (R[None] @ c_tip[:, None, :, :, None])[..., 0]  # (G, m, n, 3)
    nw = (R[None] @ n_tip[:, None, :, :, None])[..., 0]

    # per contact-type group: whitened free basis and the projector onto the complement of its range
    P = np.empty((G, m, n, 6, 6))
    w = [None] * n
    groups = problem.groups
    Bpinv = {}
    Ts = {}
    for ct, idx in groups:
        Psi, T = free_basis_and_tangent(ct, d[:, :, idx], nw[:, :, idx])
        B = W[None][:, :, idx] @ Psi  # (G, m, g, 6, k)
        Bt = np.swapaxes(B, -1, -2)
        Bp = inv_small(Bt @ B) @ Bt  # (G, m, g, k, 6): least-squares solution operator of the basis
        P[:, :, idx] = EYE6 - B @ Bp
        Bpinv[ct] = Bp
        Ts[ct] = T
    if problem.mask is not None:
        P *= problem.mask[None, :, :, None, None]
    # object-twist normal equations, rank revealing
    PA = P @ A[None]  # (G, m, n, 6, 6)
    At = np.swapaxes(A, -1, -2)[None]
    Hf = At @ PA
    gf = (np.swapaxes(PA, -1, -2) @ z[None, ..., None])[..., 0]
    H = Hf.sum(axis=2)
    g = gf.sum(axis=2)
    if exact_rank:
        Hp, rank = _pinv_sym_numpy(H, RANK_RTOL)
        V = (Hp @ g[..., None])[..., 0]
    else:
        Hp, rank = _shifted_inverse(H), None
        V = (Hp @ g[..., None])[..., 0]
        V = V + (Hp @ (g - (H @ V[..., None])[..., 0])[..., None])[..., 0]  # one refinement step
    q = z[None] - (A[None] @ V[:, :, None, :, None])[..., 0]  # (G, m, n, 6)
    e = (P @ q[..., None])[..., 0]
    cost = np.sum((e * e).reshape(G, -1), axis=1)
    for ct, idx in groups:
        wg = (Bpinv[ct] @ q[:, :, idx, :, None])[..., 0]
        for k, i in enumerate(idx):
            w[i] = wg[:, :, k]
    cf = np.sum(z[None] * (P @ z[None, ..., None])[..., 0], axis=-1)
    out = Evaluation(cost, e, V, w, d, nw, c_tip, dc_tip if need_j else None, rank, Hf, gf, cf)
    if not need_j:
        return out

    # Kaufman Jacobian: column (i, a) = -(P_B h - P_B A t), h = W dΨ_ia w_i on finger i,
    # t = H^+ A_i^T P_i h_i (P_B: the per-finger projectors)
    dd = R[None, :, :, None] @ np.swapaxes(dc_tip, -1, -2)[:, None, :, :, :, None]  # (G, m, n, 2, 3, 1)
    dd = dd[..., 0]
    dnw = (R[None, :, :, None] @ np.swapaxes(dn_tip, -1, -2)[:, None, :, :, :, None])[..., 0]
    h = np.empty((G, m, n, 2, 6))
    for ct, idx in groups:
        wg = np.stack([w[i] for i in idx], axis=2)[:, :, :, None, :]  # (G, m, g, 1, k)
        T = None if Ts[ct] is None else Ts[ct][:, :, :, None]
        h[:, :, idx] = _dpsi_w(ct, d[:, :, idx, None], nw[:, :, idx, None], T, wg, dd[:, :, idx], dnw[:, :, idx])
    h = (W[None, :, :, None] @ h[..., None])[..., 0]
    Ph = (P[:, :, :, None] @ h[..., None])[..., 0]  # (G, m, n, 2, 6)
    u = (np.swapaxes(PA, -1, -2)[:, :, :, None] @ Ph[..., None])[..., 0]  # (G, m, n, 2, 6)
    U = u.reshape(G, m, 2 * n, 6)
    t = Hp @ np.swapaxes(U, -1, -2)  # (G, m, 6, 2n)
    # J^T J = Σ_samples [blockdiag(Ph Ph^T) - U H^+ U^T];  J^T e = Σ_samples [t^T (g - H V) - Ph·e_i]
    blocks = (Ph @ np.swapaxes(Ph, -1, -2)).sum(axis=1)  # (G, n, 2, 2)
    JtJ = -(U @ t).sum(axis=1)
    ar = np.arange(n)
    JtJ.reshape(G, n, 2, n, 2)[:, ar, :, ar, :] += np.moveaxis(blocks, 1, 0)
    rV = g - (H @ V[..., None])[..., 0]  # zero up to round-off at the solved object twist
    Jte = (np.swapaxes(t, -1, -2) @ rV[..., None])[..., 0].sum(axis=1) - np.sum(Ph * e[:, :, :, None, :], axis=(1, 4)).reshape(G, 2 * n)
    out.JtJ = 0.5 * (JtJ + np.swapaxes(JtJ, -1, -2))
    out.Jte = Jte
    if full_jacobian:
        J = PA @ t[:, :, None]  # (G, m, n, 6, 2n)
        J.reshape(G, m, n, 6, n, 2)[:, :, ar, :, ar, :] -= np.moveaxis(np.swapaxes(Ph, -1, -2), 2, 0)
        out.J = J
    return out


def relative_twists(V: np.ndarray, centroid: np.ndarray, p: np.ndarray, twists: np.ndarray, cw: np.ndarray):
    """Relative twist object − fingertip of each finger at its contact point, world axes.

    ``V (..., 6)``: object twist as in :class:`Evaluation` (world axes, linear part at ``centroid (3,)``);
    ``p (n, 3)``: tip origins; ``twists (n, 6)``: the tips' ``LOCAL_WORLD_ALIGNED`` twists; ``cw (..., n, 3)``:
    the contact points (world). Returns ``(ω_rel, v_rel) (..., n, 3)``, ``v_rel`` the velocity of the object's
    material point at the contact relative to the tip's.
    """
    w_o = V[..., None, 3:]
    v_o = V[..., None, :3] + cross(w_o, cw - centroid)
    w_f = twists[:, 3:]
    v_f = twists[:, :3] + cross(w_f, cw - p)
    return w_o - w_f, v_o - v_f


def _dpsi_w(ct: ContactType, d, n, T, w, dd, dn):
    """``dΨ/dδ_a @ w`` (..., 6) for tangent steps of the contacts; ``dd``, ``dn`` (..., 3) broadcast with ``d``, ``n``."""
    shape = np.broadcast_shapes(d.shape, dd.shape)[:-1] + (6,)
    out = np.zeros(shape)
    if ct is ContactType.ROLLING_TWIST:
        out[..., :3] = cross(dd, w)
        return out
    # a smooth tangent basis through T: T(δ) = (I - n n^T) T  =>  dT = -n (dn^T T)
    Tw = (T @ w[..., None])[..., 0]
    dTw = -n * np.sum(dn * Tw, axis=-1, keepdims=True)
    if ct is ContactType.ROLLING:
        out[..., :3] = cross(dd, Tw) + cross(d, dTw)
        out[..., 3:] = dTw
        return out
    out[..., :3] = dTw
    return out
