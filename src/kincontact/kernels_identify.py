"""Compiled (numba) normal equations of the batch identification and the landscape: cost, ``JᵀJ``, ``Jᵀe``.

The same numbers as :func:`kincontact.measure.evaluate` (its numpy code is the reference; selected with
``KINCONTACT_KERNELS=numpy``), computed with less work per sample for the two callers that need only the
cost and the Gauss–Newton blocks (:mod:`kincontact.identify`'s solver iterations, :mod:`kincontact.landscape`):

* the products that do not depend on the contacts are computed once per problem (:func:`prepare`):
  ``G = WᵀW``, ``K = WᵀA``, ``y = Wᵀz`` per sample and finger, and ``H₀ = Σ AᵀA``, ``g₀ = Σ Aᵀz`` per sample;
* no 6×6 projector is formed: with ``B = WΨ`` the object-twist normal equations are
  ``H = H₀ − Σ Cᵀ M⁻¹ C``, ``g = g₀ − Σ Cᵀ M⁻¹ b`` (``C = ΨᵀK``, ``M = ΨᵀGΨ``, ``b = Ψᵀy``, ``k × 6``, ``k × k``,
  ``k``), and the projected direction of a Jacobian column is ``P h = W (h' − Ψ M⁻¹ Ψᵀ G h')``.

The subtraction in ``H`` costs a little of ``H``'s relative accuracy, but the cost is still formed as the
squared norm of the residual ``e = z − AV − Bw`` at the solved object twist, so an error ``δV`` enters it
only to second order (exact fits still reach costs at round-off level, ``IdentifyOptions.zero_cost_rtol``).
``tests/test_identify.py`` checks this kernel against the reference to 1e-9 on all contact types and
surfaces, with masks. Surfaces the kernels do not evaluate themselves (``SURF_GIVEN``) go through
:func:`kincontact.measure.evaluate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .kernels import CT_ROLLING, CT_ROLLING_TWIST, pinv_one_kernel, scene_codes, surface_kernel

__all__ = ["Prepared", "prepare", "normal_terms_kernel", "grid_cost_kernel", "retract_kernel", "fit_stats_kernel"]

# as kincontact.kernels: one compilation per function, cached on disk, numpy's error model
_jit = njit(cache=True, error_model="numpy")
_inl = njit(cache=True, error_model="numpy", inline="always")


@dataclass(frozen=True)
class Prepared:
    """A problem's contact-independent products in the kernel's layout (float64 / int64, C-contiguous).

    ``R (m,n,3,3)``, ``A, W (m,n,6,6)``, ``z (m,n,6)``, ``mask (m,n)`` (ones when none) as in
    :class:`kincontact.measure.Problem`; ``Gw = WᵀW``, ``K = WᵀA`` ``(m,n,6,6)`` (``(1,1,6,6)`` zeros with ``diag``),
    ``y = Wᵀz (m,n,6)``;
    ``H0 = Σ_i mask AᵀA (m,6,6)``, ``g0 = Σ_i mask Aᵀz (m,6)``; the scene's codes; ``given``: whether a
    surface needs :func:`kincontact.measure.evaluate` (``SURF_GIVEN``); ``diag``: every ``W`` is diagonal (the
    default weighting, and any diagonal covariance), its diagonal ``wd (m,n,6)``, and ``r (m,n,3)`` the tip origins
    relative to the centroid (``A = W X``, ``X = [[I, −[r]×], [0, I]]``: products with ``A`` by ``wd`` and ``r``).
    """

    R: np.ndarray
    A: np.ndarray
    W: np.ndarray
    z: np.ndarray
    mask: np.ndarray
    Gw: np.ndarray
    K: np.ndarray
    y: np.ndarray
    H0: np.ndarray
    g0: np.ndarray
    ctype: np.ndarray
    skind: np.ndarray
    spar: np.ndarray
    given: bool
    diag: bool
    wd: np.ndarray
    r: np.ndarray

    def args(self) -> tuple:
        """The arrays :func:`normal_terms_kernel` takes before ``s``, in its order."""
        return (self.R, self.A, self.W, self.z, self.mask, self.Gw, self.K, self.y, self.H0, self.g0, self.ctype, self.skind,
                self.spar, self.diag, self.wd, self.r)


def prepare(problem) -> Prepared:
    """The :class:`Prepared` products of a :class:`kincontact.measure.Problem` (computed once per problem)."""
    f = np.ascontiguousarray
    m, n = problem.m, problem.n
    mask = np.ones((m, n)) if problem.mask is None else f(np.broadcast_to(problem.mask, (m, n)), dtype=float)
    W, A, z = f(problem.W, dtype=float), f(problem.A, dtype=float), f(problem.z, dtype=float)
    Gw, K, y, H0, g0, wd, diag = _products_kernel(W, A, z, mask)
    ct, kind, par, todo, _ = scene_codes(tuple(problem.scene.surfaces), tuple(problem.scene.contact_types))
    return Prepared(f(problem.R, dtype=float), A, W, z, mask, Gw, K, y, H0, g0, ct, kind, par, bool(len(todo)), diag, wd,
                    f(problem.r, dtype=float))


@_jit
def _products_kernel(W, A, z, mask):
    """``(G = WᵀW, K = WᵀA, y = Wᵀz, H0 = Σ mask AᵀA, g0 = Σ mask Aᵀz, diag(W), every W exactly diagonal)``
    (:class:`Prepared`); with every ``W`` diagonal, ``G`` and ``K`` (which the diagonal path does not read) are one zero block."""
    m, n = W.shape[0], W.shape[1]
    y = np.empty((m, n, 6))
    H0 = np.zeros((m, 6, 6))
    g0 = np.zeros((m, 6))
    wd = np.empty((m, n, 6))
    diag = True
    for j in range(m):
        for i in range(n):
            Wi, Ai, zi, mk = W[j, i], A[j, i], z[j, i], mask[j, i]
            for a in range(6):
                wd[j, i, a] = Wi[a, a]
                acc = 0.0
                accg = 0.0
                for q in range(6):
                    if q != a and Wi[a, q] != 0.0:
                        diag = False
                    acc += Wi[q, a] * zi[q]
                    accg += Ai[q, a] * zi[q]
                y[j, i, a] = acc
                g0[j, a] += mk * accg
                for c in range(a, 6):
                    acch = 0.0
                    for q in range(6):
                        acch += Ai[q, a] * Ai[q, c]
                    H0[j, a, c] += mk * acch
            for a in range(6):
                for c in range(a):
                    H0[j, a, c] = H0[j, c, a]
    if diag:
        return np.zeros((1, 1, 6, 6)), np.zeros((1, 1, 6, 6)), y, H0, g0, wd, diag  # read at [0, 0] only (none)
    Gw = np.empty((m, n, 6, 6))
    K = np.empty((m, n, 6, 6))
    for j in range(m):
        for i in range(n):
            Wi, Ai = W[j, i], A[j, i]
            for a in range(6):
                for c in range(6):
                    acc = 0.0
                    acck = 0.0
                    for q in range(6):
                        acc += Wi[q, a] * Wi[q, c]
                        acck += Wi[q, a] * Ai[q, c]
                    Gw[j, i, a, c] = acc
                    K[j, i, a, c] = acck
    return Gw, K, y, H0, g0, wd, diag


@_inl
def _tangent(v, T):
    """The tangent basis ``T (3, 2)`` of the unit ``v`` (:func:`kincontact.surfaces.tangent_basis`): ``e1 = v × ref``
    (``ref = e_y`` if ``|v_x| > 0.8`` else ``e_x``, normalised), ``e2 = v × e1``."""
    if abs(v[0]) > 0.8:
        a0, a1, a2 = -v[2], 0.0, v[0]
    else:
        a0, a1, a2 = 0.0, v[2], -v[1]
    nr = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / nr, a1 / nr, a2 / nr
    T[0, 0], T[1, 0], T[2, 0] = a0, a1, a2
    T[0, 1] = v[1] * a2 - v[2] * a1
    T[1, 1] = v[2] * a0 - v[0] * a2
    T[2, 1] = v[0] * a1 - v[1] * a0


@_jit
def retract_kernel(s, delta):
    """:func:`kincontact.measure.retract` of unit directions ``s (n, 3)`` by tangent steps ``delta (2n,)``."""
    n = s.shape[0]
    out = np.empty((n, 3))
    T = np.empty((3, 2))
    for i in range(n):
        _tangent(s[i], T)
        acc = 0.0
        for k in range(3):
            out[i, k] = s[i, k] + (T[k, 0] * delta[2 * i] + T[k, 1] * delta[2 * i + 1])  # measure.retract's order
            acc += out[i, k] * out[i, k]
        nr = np.sqrt(acc)
        for k in range(3):
            out[i, k] /= nr
    return out


@_inl
def _basis(ct, d, nw, Psi, T):
    """The free basis ``Psi (6, k)`` (``contact.free_basis``) and, for rolling/sliding, the tangent basis ``T (3, 2)``
    of the world normal ``nw`` (``surfaces.tangent_basis``); returns ``k``."""
    for a in range(6):
        for b in range(3):
            Psi[a, b] = 0.0
    if ct == CT_ROLLING_TWIST:
        Psi[0, 1], Psi[0, 2] = -d[2], d[1]
        Psi[1, 0], Psi[1, 2] = d[2], -d[0]
        Psi[2, 0], Psi[2, 1] = -d[1], d[0]
        Psi[3, 0] = Psi[4, 1] = Psi[5, 2] = 1.0
        return 3
    _tangent(nw, T)
    for b in range(2):
        t0, t1, t2 = T[0, b], T[1, b], T[2, b]
        if ct == CT_ROLLING:
            Psi[0, b] = d[1] * t2 - d[2] * t1
            Psi[1, b] = d[2] * t0 - d[0] * t2
            Psi[2, b] = d[0] * t1 - d[1] * t0
            Psi[3, b], Psi[4, b], Psi[5, b] = t0, t1, t2
        else:
            Psi[0, b], Psi[1, b], Psi[2, b] = t0, t1, t2
    return 2


@_inl
def _dpsi(ct, d, nw, T, w, dd, dn, h):
    """``dΨ/dδ_a w (6,)`` into ``h`` for the contact's derivatives ``dd, dn (3,)`` (``measure._dpsi_w``'s formula)."""
    for q in range(6):
        h[q] = 0.0
    if ct == CT_ROLLING_TWIST:
        h[0] = dd[1] * w[2] - dd[2] * w[1]
        h[1] = dd[2] * w[0] - dd[0] * w[2]
        h[2] = dd[0] * w[1] - dd[1] * w[0]
        return
    tw0 = T[0, 0] * w[0] + T[0, 1] * w[1]
    tw1 = T[1, 0] * w[0] + T[1, 1] * w[1]
    tw2 = T[2, 0] * w[0] + T[2, 1] * w[1]
    dot = dn[0] * tw0 + dn[1] * tw1 + dn[2] * tw2
    e0, e1, e2 = -nw[0] * dot, -nw[1] * dot, -nw[2] * dot
    if ct == CT_ROLLING:
        h[0] = (dd[1] * tw2 - dd[2] * tw1) + (d[1] * e2 - d[2] * e1)
        h[1] = (dd[2] * tw0 - dd[0] * tw2) + (d[2] * e0 - d[0] * e2)
        h[2] = (dd[0] * tw1 - dd[1] * tw0) + (d[0] * e1 - d[1] * e0)
        h[3], h[4], h[5] = e0, e1, e2
    else:
        h[0], h[1], h[2] = e0, e1, e2


@_inl
def _inv_sym(M, Mi, k):
    """Inverse of the symmetric 2x2 or 3x3 ``M`` into ``Mi`` (adjugate)."""
    if k == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        Mi[0, 0], Mi[0, 1] = M[1, 1] / det, -M[0, 1] / det
        Mi[1, 0], Mi[1, 1] = -M[1, 0] / det, M[0, 0] / det
        return
    Mi[0, 0] = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    Mi[0, 1] = M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]
    Mi[0, 2] = M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]
    Mi[1, 1] = M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]
    Mi[1, 2] = M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]
    Mi[2, 2] = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    det = M[0, 0] * Mi[0, 0] + M[0, 1] * Mi[0, 1] + M[0, 2] * Mi[0, 2]
    Mi[1, 0], Mi[2, 0], Mi[2, 1] = Mi[0, 1], Mi[0, 2], Mi[1, 2]
    for a in range(3):
        for b in range(3):
            Mi[a, b] /= det


@_inl
def _chol_shifted(H, eps, L):
    """Cholesky factor ``L`` of ``H + eps I`` (6x6, lower); the shift grows tenfold until it succeeds (a matrix
    that is PSD only up to round-off)."""
    for _attempt in range(40):
        ok = True
        for j in range(6):
            acc = H[j, j] + eps
            for q in range(j):
                acc -= L[j, q] * L[j, q]
            if not acc > 0.0:
                ok = False
                break
            L[j, j] = np.sqrt(acc)
            for i in range(j + 1, 6):
                acc = H[i, j]
                for q in range(j):
                    acc -= L[i, q] * L[j, q]
                L[i, j] = acc / L[j, j]
        if ok:
            return
        eps = 10.0 * eps + 1e-300


@_inl
def _chol_try(H, L):
    """Cholesky factor ``L`` of the 6x6 ``H`` (lower); False if a pivot is not positive."""
    for j in range(6):
        acc = H[j, j]
        for q in range(j):
            acc -= L[j, q] * L[j, q]
        if not acc > 0.0:
            return False
        L[j, j] = np.sqrt(acc)
        for i in range(j + 1, 6):
            acc = H[i, j]
            for q in range(j):
                acc -= L[i, q] * L[j, q]
            L[i, j] = acc / L[j, j]
    return True


@_inl
def _pinv_fast(H, rank_rtol, Hp, L, col, tmp, work, lam, Q):
    """``kernels``' rank-revealing pseudo-inverse of the symmetric PSD 6x6 ``H`` into ``Hp``, returns the rank; by
    Cholesky when that proves full rank (``1/|H⁻¹|_F ≤ λ_min`` above ``rank_rtol · trace(H) ≥ rank_rtol · λ_max``:
    then ``H⁺ = H⁻¹``), by the eigendecomposition otherwise."""
    tr = 0.0
    for a in range(6):
        tr += H[a, a]
    if tr > 0.0 and _chol_try(H, L):
        fro = 0.0
        for c in range(6):
            for a in range(6):
                tmp[a] = 1.0 if a == c else 0.0
            _chol_solve(L, tmp, col)
            for a in range(6):
                Hp[a, c] = col[a]
                fro += col[a] * col[a]
        if 1.0 / np.sqrt(fro) > rank_rtol * tr:
            return 6
    return pinv_one_kernel(H, rank_rtol, Hp, work, lam, Q)


@_inl
def _chol_solve(L, b, x):
    """``x = (L Lᵀ)⁻¹ b`` (6,)."""
    for i in range(6):
        acc = b[i]
        for q in range(i):
            acc -= L[i, q] * x[q]
        x[i] = acc / L[i, i]
    for i in range(5, -1, -1):
        acc = x[i]
        for q in range(i + 1, 6):
            acc -= L[q, i] * x[q]
        x[i] = acc / L[i, i]


@_inl
def _finger_terms(ct, Rm, ci, ni, Gi, Ki, yi, wdi, ri, mk, diag, di, nwi, Pi, Ti, GPsi, M, Mii, Ci, bi, MiCi, Mibi, H, g):
    """One finger of one sample: world contact ``di`` and normal ``nwi`` from the tip's ``ci``, ``ni``, the free basis
    ``Pi`` (and tangent basis ``Ti``), ``M⁻¹`` into ``Mii``, ``C = ΨᵀK``, ``b = Ψᵀy``, ``M⁻¹C``, ``M⁻¹b``; subtracts
    ``mk CᵀM⁻¹C`` from ``H``'s upper triangle and ``mk CᵀM⁻¹b`` from ``g``. Returns ``k``."""
    for a in range(3):
        di[a] = Rm[a, 0] * ci[0] + Rm[a, 1] * ci[1] + Rm[a, 2] * ci[2]
        nwi[a] = Rm[a, 0] * ni[0] + Rm[a, 1] * ni[1] + Rm[a, 2] * ni[2]
    k = _basis(ct, di, nwi, Pi, Ti)
    if diag:
        for a in range(6):
            ga = wdi[a] * wdi[a]
            for c in range(k):
                GPsi[a, c] = ga * Pi[a, c]
    else:
        for a in range(6):  # G Psi
            for c in range(k):
                acc = 0.0
                for q in range(6):
                    acc += Gi[a, q] * Pi[q, c]
                GPsi[a, c] = acc
    for a in range(k):  # M = Psi^T G Psi
        for c in range(k):
            acc = 0.0
            for q in range(6):
                acc += Pi[q, a] * GPsi[q, c]
            M[a, c] = acc
    _inv_sym(M, Mii, k)
    for a in range(k):  # C = Psi^T K (= (G Psi)^T X with a diagonal W), b = Psi^T y
        if diag:
            u0, u1, u2 = GPsi[0, a], GPsi[1, a], GPsi[2, a]
            Ci[a, 0], Ci[a, 1], Ci[a, 2] = u0, u1, u2
            Ci[a, 3] = ri[1] * u2 - ri[2] * u1 + GPsi[3, a]
            Ci[a, 4] = ri[2] * u0 - ri[0] * u2 + GPsi[4, a]
            Ci[a, 5] = ri[0] * u1 - ri[1] * u0 + GPsi[5, a]
        else:
            for c in range(6):
                acc = 0.0
                for q in range(6):
                    acc += Pi[q, a] * Ki[q, c]
                Ci[a, c] = acc
        acc = 0.0
        for q in range(6):
            acc += Pi[q, a] * yi[q]
        bi[a] = acc
    for a in range(k):
        for c in range(6):
            acc = 0.0
            for q in range(k):
                acc += Mii[a, q] * Ci[q, c]
            MiCi[a, c] = acc
        acc = 0.0
        for q in range(k):
            acc += Mii[a, q] * bi[q]
        Mibi[a] = acc
    for a in range(6):  # H -= mk C^T M^-1 C, g -= mk C^T M^-1 b
        for c in range(a, 6):
            acc = 0.0
            for q in range(k):
                acc += Ci[q, a] * MiCi[q, c]
            H[a, c] -= mk * acc
        acc = 0.0
        for q in range(k):
            acc += Ci[q, a] * Mibi[q]
        g[a] -= mk * acc
    return k


@_inl
def _solve_twist(H, g, H0j, shift_rtol, L, V, rV, tmp):
    """Symmetrise ``H`` (upper triangle given) and solve the object twist ``V = (H + εI)⁻¹ g`` with one refinement
    step, as kincontact.kernels (``ε = shift_rtol`` · mean eigenvalue), plus the round-off of the subtraction in ``H``
    (a few ulps of ``H₀``) so that a structurally singular ``H`` stays positive definite; ``L`` its Cholesky factor."""
    tr = 0.0
    tr0 = 0.0
    for a in range(6):
        tr += H[a, a]
        tr0 += H0j[a, a]
        for c in range(a):
            H[a, c] = H[c, a]
    _chol_shifted(H, shift_rtol * tr / 6.0 + 64.0 * 2.220446049250313e-16 * tr0 / 6.0 + 1e-300, L)
    _chol_solve(L, g, V)
    for a in range(6):
        acc = g[a]
        for q in range(6):
            acc -= H[a, q] * V[q]
        rV[a] = acc
    _chol_solve(L, rV, tmp)
    for a in range(6):
        V[a] += tmp[a]


@_inl
def _finger_residual(k, MiCi, Mibi, Pi, V, zi, Ai, Wi, wdi, ri, mk, diag, wi, p, ei):
    """The finger's contact velocities ``wi = M⁻¹(b − C V)`` and residual ``ei = mk (z − A V − W Ψ w)``; returns ``|ei|²``."""
    for a in range(k):
        acc = Mibi[a]
        for q in range(6):
            acc -= MiCi[a, q] * V[q]
        wi[a] = acc
    for a in range(6):
        acc = 0.0
        for q in range(k):
            acc += Pi[a, q] * wi[q]
        p[a] = acc
    out = 0.0
    if diag:  # e = mk (z - W (X V + Psi w)), X V = (v - r x w, w)
        p[0] += V[0] - (ri[1] * V[5] - ri[2] * V[4])
        p[1] += V[1] - (ri[2] * V[3] - ri[0] * V[5])
        p[2] += V[2] - (ri[0] * V[4] - ri[1] * V[3])
        for a in range(3, 6):
            p[a] += V[a]
        for a in range(6):
            ei[a] = mk * (zi[a] - wdi[a] * p[a])
            out += ei[a] * ei[a]
    else:
        for a in range(6):
            acc = zi[a]
            for q in range(6):
                acc -= Ai[a, q] * V[q] + Wi[a, q] * p[q]
            ei[a] = mk * acc
            out += ei[a] * ei[a]
    return out


@_jit
def normal_terms_kernel(R, A, W, z, mask, Gw, K, y, H0, g0, ctype, skind, spar, diag, wd, rr, s, need_j, shift_rtol, exact, rank_rtol):
    """Cost ``(G,)`` and (with ``need_j``) ``JᵀJ (G, 2n, 2n)``, ``Jᵀe (G, 2n)`` at ray directions ``s (G, n, 3)``:
    :func:`kincontact.measure.evaluate`'s ``cost``, ``JtJ``, ``Jte`` (built-in surfaces only; arrays of :class:`Prepared`).
    With ``diag`` (every ``W`` diagonal, ``wd``) the products with ``W``, ``G`` and ``A = W X`` use the diagonal and
    the tip offsets ``rr`` instead of the 6x6 matrices. Where the object-twist step is rank-deficient (fewer fingers
    than it needs) the derivatives depend on the shift's round-off, as the reference's do; the cost does not.

    With ``exact`` the object-twist step is ``evaluate(exact_rank=True)``'s (rank-revealing pseudo-inverse, eigenvalues
    below ``rank_rtol`` of the largest dropped: minimum-norm object twist, derivatives free of the shift) and the
    per-sample results are returned too: ``(cost, JᵀJ, Jᵀe, V (G,m,6), w (G,m,n,3), d, nw (G,m,n,3), rank (G,m),
    H⁺ (G,m,6,6), c_tip (G,n,3), dc_tip (G,n,3,2))``; otherwise those arrays are placeholders."""
    G, n = s.shape[0], s.shape[1]
    m = R.shape[0]
    n2 = 2 * n
    cost = np.zeros(G)
    JtJ = np.zeros((G, n2, n2))
    Jte = np.zeros((G, n2))
    c_tip = np.empty((n, 3))
    n_tip = np.empty((n, 3))
    dc_tip = np.zeros((n, 3, 2))
    dn_tip = np.zeros((n, 3, 2))
    J3 = np.empty((3, 3))
    S3 = np.empty((3, 3))
    E3 = np.empty((3, 2))
    Psi = np.zeros((n, 6, 3))
    T = np.zeros((n, 3, 2))
    GPsi = np.empty((6, 3))
    M = np.empty((3, 3))
    Mi = np.zeros((n, 3, 3))
    C = np.empty((n, 3, 6))
    MiC = np.empty((n, 3, 6))
    b = np.empty((n, 3))
    Mib = np.empty((n, 3))
    kf = np.empty(n, dtype=np.int64)
    H = np.empty((6, 6))
    g = np.empty(6)
    L = np.zeros((6, 6))
    colv = np.empty(6)
    V = np.empty(6)
    rV = np.empty(6)
    tmp = np.empty(6)
    d = np.empty((n, 3))
    nw = np.empty((n, 3))
    w = np.empty((n, 3))
    e = np.empty((n, 6))
    dd = np.empty(3)
    dn = np.empty(3)
    h = np.empty(6)
    Gh = np.empty(6)
    p = np.empty(6)
    sv = np.empty(3)
    Ph = np.empty((n2, 6))
    U = np.empty((n2, 6))
    t = np.empty((6, n2))
    Gx, mx = (G, m) if exact else (1, 1)
    V_out = np.zeros((Gx, mx, 6))
    w_out = np.zeros((Gx, mx, n, 3))
    d_out = np.zeros((Gx, mx, n, 3))
    nw_out = np.zeros((Gx, mx, n, 3))
    rank_out = np.zeros((Gx, mx), dtype=np.int64)
    Hp_out = np.zeros((Gx, mx, 6, 6))
    ctip_out = np.zeros((G, n, 3))
    dctip_out = np.zeros((G, n, 3, 2))
    Hp = np.zeros((6, 6))
    work = np.empty((6, 6))
    lam = np.empty(6)
    Qe = np.empty((6, 6))
    for gi in range(G):
        for i in range(n):
            surface_kernel(skind[i], spar[i], s[gi, i], c_tip[i], n_tip[i], dc_tip[i], dn_tip[i], need_j, J3, S3, E3)
            for a in range(3):
                ctip_out[gi, i, a] = c_tip[i, a]
                for c in range(2):
                    dctip_out[gi, i, a, c] = dc_tip[i, a, c]
        for j in range(m):
            for a in range(6):
                g[a] = g0[j, a]
                for c in range(6):
                    H[a, c] = H0[j, a, c]
            for i in range(n):
                jg, ig = (0, 0) if diag else (j, i)
                kf[i] = _finger_terms(ctype[i], R[j, i], c_tip[i], n_tip[i], Gw[jg, ig], K[jg, ig], y[j, i], wd[j, i], rr[j, i], mask[j, i],
                                      diag, d[i], nw[i], Psi[i], T[i], GPsi, M, Mi[i], C[i], b[i], MiC[i], Mib[i], H, g)
            if exact:  # rank-revealing: minimum-norm object twist (as measure.evaluate(exact_rank=True))
                for a in range(6):
                    for c in range(a):
                        H[a, c] = H[c, a]
                rank_out[gi, j] = _pinv_fast(H, rank_rtol, Hp, L, colv, rV, work, lam, Qe)
                for a in range(6):
                    acc = 0.0
                    for q in range(6):
                        acc += Hp[a, q] * g[q]
                    V[a] = acc
                    V_out[gi, j, a] = acc
                    for c in range(6):
                        Hp_out[gi, j, a, c] = Hp[a, c]
            else:
                _solve_twist(H, g, H0[j], shift_rtol, L, V, rV, tmp)
            for i in range(n):
                cost[gi] += _finger_residual(kf[i], MiC[i], Mib[i], Psi[i], V, z[j, i], A[j, i], W[j, i], wd[j, i], rr[j, i], mask[j, i],
                                             diag, w[i], p, e[i])
                if exact:
                    for a in range(3):
                        w_out[gi, j, i, a] = w[i, a] if a < kf[i] else 0.0
                        d_out[gi, j, i, a] = d[i, a]
                        nw_out[gi, j, i, a] = nw[i, a]
            if not need_j:
                continue
            # Kaufman Jacobian: column (i, a) is -(P h - P A t), P h = mk W (h' - Psi M^-1 Psi^T G h'), h' = dPsi_ia w_i,
            # U = A^T P h (P symmetric and idempotent), t = H^+ U^T
            for i in range(n):
                k = kf[i]
                Rm = R[j, i]
                Gi, Wi, Ai, Pi = Gw[0, 0] if diag else Gw[j, i], W[j, i], A[j, i], Psi[i]
                mk = mask[j, i]
                for a in range(2):
                    col = 2 * i + a
                    for q in range(3):
                        dd[q] = Rm[q, 0] * dc_tip[i, 0, a] + Rm[q, 1] * dc_tip[i, 1, a] + Rm[q, 2] * dc_tip[i, 2, a]
                        dn[q] = Rm[q, 0] * dn_tip[i, 0, a] + Rm[q, 1] * dn_tip[i, 1, a] + Rm[q, 2] * dn_tip[i, 2, a]
                    _dpsi(ctype[i], d[i], nw[i], T[i], w[i], dd, dn, h)
                    if diag:
                        for q in range(6):
                            Gh[q] = wd[j, i, q] * wd[j, i, q] * h[q]
                    else:
                        for q in range(6):
                            acc = 0.0
                            for r in range(6):
                                acc += Gi[q, r] * h[r]
                            Gh[q] = acc
                    for c in range(k):
                        acc = 0.0
                        for q in range(6):
                            acc += Pi[q, c] * Gh[q]
                        tmp[c] = acc
                    for c in range(k):
                        acc = 0.0
                        for q in range(k):
                            acc += Mi[i, c, q] * tmp[q]
                        sv[c] = acc
                    for q in range(6):
                        acc = h[q]
                        for c in range(k):
                            acc -= Pi[q, c] * sv[c]
                        p[q] = acc
                    if diag:  # P h = mk W p;  U = mk A^T P h = mk X^T (W P h), X^T x = (x_v, r x x_v + x_w)
                        wdi, ri = wd[j, i], rr[j, i]
                        for q in range(6):
                            Ph[col, q] = mk * wdi[q] * p[q]
                            tmp[q] = wdi[q] * Ph[col, q]
                        U[col, 0], U[col, 1], U[col, 2] = mk * tmp[0], mk * tmp[1], mk * tmp[2]
                        U[col, 3] = mk * (ri[1] * tmp[2] - ri[2] * tmp[1] + tmp[3])
                        U[col, 4] = mk * (ri[2] * tmp[0] - ri[0] * tmp[2] + tmp[4])
                        U[col, 5] = mk * (ri[0] * tmp[1] - ri[1] * tmp[0] + tmp[5])
                    else:
                        for q in range(6):
                            acc = 0.0
                            for r in range(6):
                                acc += Wi[q, r] * p[r]
                            Ph[col, q] = mk * acc
                        for q in range(6):
                            acc = 0.0
                            for r in range(6):
                                acc += Ai[r, q] * Ph[col, r]
                            U[col, q] = mk * acc
            for c in range(n2):  # t = (H + εI)⁻¹ U^T, or H⁺ U^T
                if exact:
                    for a in range(6):
                        acc = 0.0
                        for q in range(6):
                            acc += Hp[a, q] * U[c, q]
                        t[a, c] = acc
                else:
                    _chol_solve(L, U[c], colv)
                    for a in range(6):
                        t[a, c] = colv[a]
            for a in range(6):
                acc = g[a]
                for q in range(6):
                    acc -= H[a, q] * V[q]
                rV[a] = acc
            JtJg, Jteg = JtJ[gi], Jte[gi]
            for r in range(n2):
                for c in range(r, n2):
                    acc = 0.0
                    for q in range(6):
                        acc += U[r, q] * t[q, c]
                    JtJg[r, c] -= acc
            for i in range(n):
                for a in range(2):
                    ca = 2 * i + a
                    for c in range(a, 2):
                        cb = 2 * i + c
                        acc = 0.0
                        for q in range(6):
                            acc += Ph[ca, q] * Ph[cb, q]
                        JtJg[ca, cb] += acc
                    acc = 0.0
                    for q in range(6):
                        acc += t[q, ca] * rV[q] - Ph[ca, q] * e[i, q]
                    Jteg[ca] += acc
        if need_j:
            JtJg = JtJ[gi]
            for r in range(n2):
                for c in range(r):
                    JtJg[r, c] = JtJg[c, r]
    return cost, JtJ, Jte, V_out, w_out, d_out, nw_out, rank_out, Hp_out, ctip_out, dctip_out


@_jit
def fit_stats_kernel(W, A, d, nw, ctype, Hp, w, want_hat):
    """Statistics of the per-sample least-squares fit of object twist and contact velocities (whitened design
    ``X = [A | B_1 … B_n]``, ``B_i = W_i Ψ_i``) at the contacts ``d, nw (m,n,3)`` (world), for
    :func:`kincontact.identify._fit_operators`: the hat matrix's diagonal ``(m,n,6)``, per finger
    ``Σ_samples tr(B_i C_ii B_iᵀ)`` and the fitted energy ``Σ_samples |B_i w_i|²`` ``(n,)``, from ``Hp (m,6,6)``
    the pseudo-inverse of the object-twist normal matrix and ``w (m,n,3)`` the fitted contact velocities (padded);
    without ``want_hat`` the hat diagonal is left zero."""
    m, n = W.shape[0], W.shape[1]
    hat = np.zeros((m, n, 6))
    noise = np.zeros(n)
    energy = np.zeros(n)
    Psi = np.zeros((6, 3))
    T = np.zeros((3, 2))
    B = np.empty((6, 3))
    M = np.empty((3, 3))
    Mi = np.zeros((3, 3))
    BMi = np.empty((6, 3))
    Rg = np.empty((6, 6))
    Q = np.empty((6, 6))
    PA = np.empty((6, 6))
    QH = np.empty((6, 6))
    for j in range(m):
        H = Hp[j]
        for i in range(n):
            k = _basis(ctype[i], d[j, i], nw[j, i], Psi, T)
            Wi, Ai = W[j, i], A[j, i]
            for a in range(6):
                for c in range(k):
                    acc = 0.0
                    for q in range(6):
                        acc += Wi[a, q] * Psi[q, c]
                    B[a, c] = acc
            for a in range(k):
                for c in range(k):
                    acc = 0.0
                    for q in range(6):
                        acc += B[q, a] * B[q, c]
                    M[a, c] = acc
            _inv_sym(M, Mi, k)
            en = 0.0
            for a in range(6):
                acc = 0.0
                for c in range(k):
                    acc += B[a, c] * w[j, i, c]
                    acc2 = 0.0
                    for q in range(k):
                        acc2 += B[a, q] * Mi[q, c]
                    BMi[a, c] = acc2
                en += acc * acc
            energy[i] += en
            for a in range(6):  # the range projector R = B M^-1 B^T = I - P
                for c in range(6):
                    acc = 0.0
                    for q in range(k):
                        acc += BMi[a, q] * B[c, q]
                    Rg[a, c] = acc
            for a in range(6):  # Q = R A, PA = A - Q
                for c in range(6):
                    acc = 0.0
                    for q in range(6):
                        acc += Rg[a, q] * Ai[q, c]
                    Q[a, c] = acc
                    PA[a, c] = Ai[a, c] - acc
            for a in range(6):
                for c in range(6):
                    acc = 0.0
                    for q in range(6):
                        acc += Q[a, q] * H[q, c]
                    QH[a, c] = acc
            tq = 0.0
            for a in range(6):
                for c in range(6):
                    tq += QH[a, c] * Q[a, c]
            if want_hat:
                for a in range(6):
                    hp = 0.0
                    for c in range(6):
                        acc = 0.0
                        for q in range(6):
                            acc += PA[a, q] * H[q, c]
                        hp += acc * PA[a, c]
                    hat[j, i, a] = Rg[a, a] + hp
            noise[i] += k + tq
    return hat, noise, energy


@_jit
def grid_cost_kernel(R, A, W, z, mask, Gw, K, y, H0, g0, ctype, skind, spar, diag, wd, rr, atom_s, atom_finger, point_atoms, shift_rtol):
    """Cost ``(P,)`` (as :func:`normal_terms_kernel`'s) at ``P`` estimates that share directions: estimate ``p`` has
    finger ``i`` at ``atom_s[point_atoms[p, i]] (3,)`` (an atom of finger ``atom_finger[...] = i``). The per-finger
    terms are computed once per atom and sample and summed per estimate: a landscape grid whose fingers follow
    one axis each costs per point only the object-twist solve and the residuals."""
    NA = atom_s.shape[0]
    P, n = point_atoms.shape[0], point_atoms.shape[1]
    m = R.shape[0]
    c_at = np.empty((NA, 3))
    n_at = np.empty((NA, 3))
    dc = np.zeros((3, 2))
    dnn = np.zeros((3, 2))
    J3 = np.empty((3, 3))
    S3 = np.empty((3, 3))
    E3 = np.empty((3, 2))
    for a in range(NA):
        f = atom_finger[a]
        surface_kernel(skind[f], spar[f], atom_s[a], c_at[a], n_at[a], dc, dnn, False, J3, S3, E3)
    Psi = np.zeros((NA, 6, 3))
    MiC = np.zeros((NA, 3, 6))
    Mib = np.zeros((NA, 3))
    dH = np.zeros((NA, 6, 6))
    dg = np.zeros((NA, 6))
    k_at = np.zeros(NA, dtype=np.int64)
    d = np.empty(3)
    nw = np.empty(3)
    T = np.zeros((3, 2))
    GPsi = np.empty((6, 3))
    M = np.empty((3, 3))
    Mi = np.zeros((3, 3))
    C = np.empty((3, 6))
    b = np.empty(3)
    H = np.empty((6, 6))
    g = np.empty(6)
    L = np.zeros((6, 6))
    V = np.empty(6)
    rV = np.empty(6)
    tmp = np.empty(6)
    w = np.empty(3)
    p = np.empty(6)
    e = np.empty(6)
    cost = np.zeros(P)
    for j in range(m):
        for a in range(NA):
            f = atom_finger[a]
            for q in range(6):
                dg[a, q] = 0.0
                for c in range(6):
                    dH[a, q, c] = 0.0
            jg, fg = (0, 0) if diag else (j, f)
            k_at[a] = _finger_terms(ctype[f], R[j, f], c_at[a], n_at[a], Gw[jg, fg], K[jg, fg], y[j, f], wd[j, f], rr[j, f], mask[j, f],
                                    diag, d, nw, Psi[a], T, GPsi, M, Mi, C, b, MiC[a], Mib[a], dH[a], dg[a])
        for pt in range(P):
            for q in range(6):
                g[q] = g0[j, q]
                for c in range(q, 6):
                    H[q, c] = H0[j, q, c]
            for i in range(n):
                a = point_atoms[pt, i]
                for q in range(6):
                    g[q] += dg[a, q]
                    for c in range(q, 6):
                        H[q, c] += dH[a, q, c]
            _solve_twist(H, g, H0[j], shift_rtol, L, V, rV, tmp)
            acc = 0.0
            for i in range(n):
                a = point_atoms[pt, i]
                acc += _finger_residual(k_at[a], MiC[a], Mib[a], Psi[a], V, z[j, i], A[j, i], W[j, i], wd[j, i], rr[j, i], mask[j, i],
                                        diag, w, p, e)
            cost[pt] += acc
    return cost
