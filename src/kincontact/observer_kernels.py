"""The observer's whole cycle compiled with numba: one call per sample, no Python in between.

:func:`cycle_kernel` is the compiled twin of :meth:`kincontact.observer.Observer.update`'s numpy path (the
reference, selected by ``KINCONTACT_KERNELS=numpy``): whitening of the sample, dynamic step (Montana's
contact equations and the covariance propagation), the per-sample consistency and contact-presence tests
(:func:`kincontact.presence.classify_fingers`), the Levenberg–Marquardt correction, the posterior with the
curvature states, the online noise estimate and the output quantities. It mirrors the reference term by
term (``tests/test_observer.py`` checks both agree to 1e-9 over sequences of cycles) and reuses the
per-finger building blocks of :mod:`kincontact.kernels` (surfaces, projections, the Kaufman Jacobian,
the rank-revealing pseudo-inverse), so the inconsistency is computed by one code.

The observer's state lives in a few fixed arrays (``float64``/``int64``, C-contiguous) that the kernel
updates in place; :class:`kincontact.observer.Observer` owns them. Only the built-in surfaces (sphere,
ellipsoid, capsule) are evaluated here; scenes with other surfaces run the reference.

numba's on-disk cache keys a kernel on its own file only: after an edit of the helpers of
:mod:`kincontact.kernels` this module inlines, delete its cache (``__pycache__/observer_kernels*``) or touch
this file, or the cycle keeps running the old helpers.

Leave-one-out and joining statistics are costs of finger subsets; within one cycle each subset's cost is
computed once (a table indexed by the subset's bit mask), so the presence test costs no extra
pseudo-inverses in the common case that every finger is in contact and consistent.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernels import (
    CT_ROLLING_TWIST,
    CT_SLIDING,
    chol_inv_kernel,
    chol_kernel,
    chol_solve_kernel,
    finger_kernel,
    sample_jacobian_kernel,
    shifted_inv_kernel,
    surface_ws_kernel,
    tangent_basis_kernel,
)
from .kernels import carve_kernel as _carve
from .presence_kernels import classify_kernel, peer_scale_kernel, pooled_presence_kernel

__all__ = [
    "cycle_kernel",
    "subset_costs_kernel",
    "top_eig_kernel",
    "CFG_SIZE",
    "STATUS_ORDER",
    "OUT_LAYOUT",
    "MAX_FINGERS",
    "work_arrays",
    "state_arrays",
]

_jit = njit(cache=True, error_model="numpy")
# the evaluation (_eval1, _solve1), the prior terms and the small solves are inlined into the cycle: a compiled call
# passes every array (and the scratch tuple of ~30) field by field, which cost ~10% of a 3-finger cycle
_inl = njit(cache=True, error_model="numpy", inline="always")

#: the subset-cost table has 2**n entries: the compiled cycle serves scenes of at most this many fingers
MAX_FINGERS = 16

# why a cycle's Levenberg–Marquardt correction stopped: the index in kincontact.solver.Status (the same order)
(LM_STEP_TOL, LM_COST_TOL, LM_GRAD_TOL, LM_ZERO_COST, LM_MAX_ITER, LM_NO_IMPROVEMENT, LM_DAMPING_OVERFLOW, LM_NON_FINITE) = range(8)
STATUS_ORDER = ("step_tol", "cost_tol", "grad_tol", "zero_cost", "max_iter", "no_improvement", "damping_overflow", "non_finite")
_EPS = float(np.finfo(np.float64).eps)
_TINY = float(np.finfo(np.float64).tiny)

# layout of the float configuration vector
(
    C_L,
    C_PROCESS,
    C_RATE_UNC,
    C_KAPPA_PROCESS,
    C_KAPPA_MAX,
    C_MEAS_STD,
    C_MIN_REL_STD,
    C_STEP_TOL,
    C_MIN_INC,
    C_NOISE_MEMORY,
    C_SPAN,
    C_CURV_RCOND,
    C_RANK_RTOL,
    C_SHIFT_RTOL,
    C_COV_FLOOR,
    C_MAX_ITER,
    C_NK,
    C_COST_TOL,
    C_GRAD_TOL,
    C_ZERO_RTOL,
    C_DAMPING_INIT,
    C_MAX_DAMPING,
    C_MAX_STEP,
    C_PRESENCE_RATIO,
) = range(24)
CFG_SIZE = 24

#: the estimate's arrays in the flat output of :func:`cycle_kernel`: (name, values per finger, shape after n);
#: the object twist (6 values: linear at the world origin, angular) follows the per-finger blocks
OUT_LAYOUT = (
    ("s", 3, (3,)),
    ("u", 2, (2,)),
    ("contact_point_tip", 3, (3,)),
    ("contact_point_world", 3, (3,)),
    ("normal_world", 3, (3,)),
    ("point_cov_tip", 9, (3, 3)),
    ("inconsistency", 1, ()),
    ("curvature", 1, ()),
)


@_inl
def _spd_inv(A, out, L, k):
    """Inverse of the symmetric positive definite ``A[:k, :k]`` into ``out``; LU (numpy) when Cholesky fails."""
    if not chol_kernel(A, L, k, 0.0):
        out[:k, :k] = np.linalg.inv(A[:k, :k])
        return
    chol_inv_kernel(L, out, k)


@_inl
def _spd_solve(A, b, x, L, k):
    """``x = A⁻¹ b`` for the symmetric ``A[:k, :k]`` (Cholesky; LU when it is not positive definite)."""
    if chol_kernel(A, L, k, 0.0):
        chol_solve_kernel(L, b, x, k)
    else:
        x[:k] = np.linalg.solve(A[:k, :k], b[:k])


@_jit
def _top_eig(A):
    """:func:`_top_eig_ws` with its own scratch."""
    k = A.shape[0]
    return _top_eig_ws(A, np.empty(k), np.empty(k), np.empty(k))


@_jit
def _top_eig_ws(A, v, p, e):
    """The largest eigenvalue of the symmetric ``A (k, k)`` (entries of order one; overwritten): Householder
    reduction to tridiagonal form, then bisection from its Gershgorin interval to 1e-15 of the end points. Both
    steps are backward stable, so the value is within a few ulps of the largest eigenvalue (numpy's ``eigvalsh``,
    which ``measure.whitening`` uses); about a third of the time of cyclic Jacobi sweeps on the dense
    covariances of joint-angle noise. ``v, p, e (k,)``: scratch."""
    k = A.shape[0]
    for i in range(k):
        e[i] = 0.0  # e[i] couples i and i + 1 in the tridiagonal form
    for c in range(k - 2):  # reflect A[c+1:, c] onto its first axis: A <- H A H on the trailing block
        alpha = 0.0
        for i in range(c + 1, k):
            alpha += A[i, c] * A[i, c]
        alpha = np.sqrt(alpha)
        if alpha == 0.0:
            e[c] = 0.0
            continue
        if A[c + 1, c] > 0.0:  # v = x - alpha e_1 without cancellation
            alpha = -alpha
        for i in range(c + 1, k):
            v[i] = A[i, c]
        v[c + 1] -= alpha
        vn = 0.0
        for i in range(c + 1, k):
            vn += v[i] * v[i]
        e[c] = alpha
        if vn == 0.0:
            continue
        beta = 2.0 / vn
        kk = 0.0
        for i in range(c + 1, k):
            acc = 0.0
            for j in range(c + 1, k):
                acc += A[i, j] * v[j]
            p[i] = beta * acc
            kk += v[i] * p[i]
        kk *= 0.5 * beta
        for i in range(c + 1, k):
            p[i] -= kk * v[i]
        for i in range(c + 1, k):
            for j in range(c + 1, k):
                A[i, j] -= v[i] * p[j] + p[i] * v[j]
    if k >= 2:
        e[k - 2] = A[k - 1, k - 2]
    lo = np.inf
    hi = -np.inf
    for i in range(k):  # Gershgorin interval of the tridiagonal form
        r = (abs(e[i - 1]) if i > 0 else 0.0) + (abs(e[i]) if i < k - 1 else 0.0)
        lo = min(lo, A[i, i] - r)
        hi = max(hi, A[i, i] + r)
    tol = 1e-15 * max(abs(lo), abs(hi))
    for _it in range(200):
        if hi - lo <= tol:
            break
        mid = 0.5 * (lo + hi)
        # every eigenvalue below mid <=> mid I - T positive definite <=> its leading minors are positive (their
        # three-term recurrence: no divisions; entries of order one, so the minors neither overflow nor underflow)
        m1 = mid - A[0, 0]
        m0 = 1.0
        pd = m1 > 0.0
        for i in range(1, k):
            if not pd:
                break
            m2 = (mid - A[i, i]) * m1 - e[i - 1] * e[i - 1] * m0
            m0 = m1
            m1 = m2
            pd = m1 > 0.0
        if pd:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


@_jit
def _whiten(C, L, floor, W, ws):
    """``measure.whitening`` of one finger: ``W (6, 6)`` from the twist covariance ``C (6, 6)``; False if ``C`` is
    not positive semidefinite. ``L``: the scene's length scale; ``floor``: ``measure.COV_FLOOR``; ``ws (4, 6, 6)``
    scratch."""
    work, Lc, Cn = ws[0], ws[1], ws[2]
    D = ws[3, 0]
    for a in range(6):
        D[a] = L if a < 3 else 1.0
    diagonal = True
    for a in range(6):
        for b in range(6):
            if a != b and C[a, b] != 0.0:
                diagonal = False
    if diagonal:  # measure.whitening's own path for diagonal covariances (a common noise model), op for op
        top = 0.0
        for a in range(6):
            top = max(top, C[a, a] / D[a] / D[a])
        for a in range(6):
            v = C[a, a] / D[a] / D[a] + floor * top
            if not v > 0.0:
                return False
            for b in range(6):
                W[a, b] = 0.0
            W[a, a] = 1.0 / np.sqrt(v) / D[a]
        return True
    big = 0.0
    for a in range(6):
        for b in range(6):
            work[a, b] = C[a, b] / D[a] / D[b]
            big = max(big, abs(work[a, b]))
    for a in range(6):
        for b in range(6):
            Cn[a, b] = work[a, b]
    top = 0.0
    if big > 0.0:
        e = math.frexp(big)[1]
        for a in range(6):
            for b in range(6):
                work[a, b] = math.ldexp(work[a, b], -e)
        top = math.ldexp(_top_eig_ws(work, ws[3, 1], ws[3, 2], ws[3, 3]), e)
    for a in range(6):
        Cn[a, a] += floor * top
    if not chol_kernel(Cn, Lc, 6, 0.0):
        return False
    # W = Lc⁻¹ / D (column scaling): forward substitution for each unit vector, the columns side by side (their
    # chains of divisions overlap; the same operations per entry)
    for i in range(6):
        for c in range(6):
            acc = 1.0 if i == c else 0.0
            for q in range(c, i):
                acc -= Lc[i, q] * W[q, c]
            W[i, c] = acc / Lc[i, i] if i >= c else 0.0
    for a in range(6):
        for b in range(6):
            W[a, b] /= D[b]
    return True


@_inl
def _eval1(R, A, W, z, mask, ctype, kf, skind, spar, s, need_j, rank_rtol, shift_rtol,
           c_tip, n_tip, dc_tip, dn_tip, d, nw, e, V, w, Hf, gf, cf, JtJ, Jte, sc):
    """``measure.evaluate`` of one sample at ``s (n, 3)`` (the default object-twist solve: shifted inverse with one
    refinement). Fills the geometry, residual ``e``, object twist ``V``, per-finger parts and (with ``need_j``)
    ``JtJ``, ``Jte``; returns the cost. ``sc``: the scratch tuple of :func:`_scratch`."""
    (J3, S3, E3, P, PA, Bp, T, Psi, B, M, Mi, H, g, Hp, work, lam, Q, q, tmp, Ph, U, t, Jd, rV, h, hw, dd, dn, ws3) = sc
    n = s.shape[0]
    for i in range(n):
        surface_ws_kernel(skind[i], spar[i], s[i], c_tip[i], n_tip[i], dc_tip[i], dn_tip[i], need_j, J3, S3, E3, ws3)
    for i in range(n):
        cf[i] = finger_kernel(R[i], W[i], A[i], z[i], mask[i], ctype[i], kf[i], c_tip[i], n_tip[i], d[i], nw[i], T[i], Psi, B, M, Mi,
                              Bp[i], P[i], PA[i], Hf[i], gf[i], tmp)
    return _solve1(R, A, W, z, ctype, kf, need_j, shift_rtol, dc_tip, dn_tip, d, nw, e, V, w, Hf, gf, JtJ, Jte, sc)


@_inl
def _solve1(R, A, W, z, ctype, kf, need_j, shift_rtol, dc_tip, dn_tip, d, nw, e, V, w, Hf, gf, JtJ, Jte, sc):
    """The part of :func:`_eval1` after the per-finger blocks (in ``Hf``, ``gf`` and the scratch ``sc``): the object
    twist, the residual, the cost (returned) and (with ``need_j``) the Gauss–Newton blocks."""
    (J3, S3, E3, P, PA, Bp, T, Psi, B, M, Mi, H, g, Hp, work, lam, Q, q, tmp, Ph, U, t, Jd, rV, h, hw, dd, dn, ws3) = sc
    n = z.shape[0]
    n2 = 2 * n
    for a in range(6):
        g[a] = 0.0
        for b in range(6):
            H[a, b] = 0.0
    for i in range(n):
        for a in range(6):
            g[a] += gf[i, a]
            for b in range(6):
                H[a, b] += Hf[i, a, b]
    shifted_inv_kernel(H, shift_rtol, Hp, work, lam, Q)
    for a in range(6):
        acc = 0.0
        for b in range(6):
            acc += Hp[a, b] * g[b]
        V[a] = acc
    for a in range(6):
        acc = 0.0
        for b in range(6):
            acc += H[a, b] * V[b]
        rV[a] = g[a] - acc
    for a in range(6):
        acc = 0.0
        for b in range(6):
            acc += Hp[a, b] * rV[b]
        tmp[a] = acc
    for a in range(6):
        V[a] += tmp[a]
    cost = 0.0
    for i in range(n):
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc += A[i, a, b] * V[b]
            q[a] = z[i, a] - acc
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc += P[i, a, b] * q[b]
            e[i, a] = acc
            cost += acc * acc
        for a in range(kf[i]):
            acc = 0.0
            for b in range(6):
                acc += Bp[i, a, b] * q[b]
            w[i, a] = acc
    if not need_j:
        return cost
    for r in range(n2):
        Jte[r] = 0.0
        for c in range(n2):
            JtJ[r, c] = 0.0
    sample_jacobian_kernel(R, W, ctype, dc_tip, dn_tip, d, nw, T, w, P, PA, Hp, H, g, V, e, JtJ, Jte, Jd, False, Ph, U, t, rV, h, hw,
                           dd, dn, tmp)
    for r in range(n2):
        for c in range(r + 1, n2):
            avg = 0.5 * (JtJ[r, c] + JtJ[c, r])
            JtJ[r, c] = avg
            JtJ[c, r] = avg
    return cost


@_inl
def _remask(mask, Hf, gf, cf, sc):
    """The per-finger blocks of the last :func:`_eval1` (unmasked) as that evaluation with ``mask`` would give them: a
    finger with mask 0 has a zero projector, so zero ``P``, ``P A``, ``Hf``, ``gf``, ``cf``; the others' blocks,
    the geometry and ``Bp`` do not depend on the mask. :func:`_solve1` then completes the masked evaluation."""
    P, PA = sc[3], sc[4]
    for i in range(mask.shape[0]):
        if mask[i] == 0.0:
            cf[i] = 0.0
            for a in range(6):
                gf[i, a] = 0.0
                for b in range(6):
                    P[i, a, b] = 0.0
                    PA[i, a, b] = 0.0
                    Hf[i, a, b] = 0.0


@_inl
def _scratch_size(n):
    """The length of the buffer :func:`_scratch` carves for ``n`` fingers (the sizes there, summed)."""
    return 306 + 132 * n + 12 * n * n


@_inl
def _scratch(buf, n):
    """Scratch arrays of :func:`_eval1` for ``n`` fingers: views into ``buf`` (:func:`_scratch_size`)."""
    n2 = 2 * n
    o = 0
    J3, o = _carve(buf, o, (3, 3))
    S3, o = _carve(buf, o, (3, 3))
    E3, o = _carve(buf, o, (3, 2))
    P, o = _carve(buf, o, (n, 6, 6))
    PA, o = _carve(buf, o, (n, 6, 6))
    Bp, o = _carve(buf, o, (n, 3, 6))
    T, o = _carve(buf, o, (n, 3, 2))
    Psi, o = _carve(buf, o, (6, 3))
    B, o = _carve(buf, o, (6, 3))
    M, o = _carve(buf, o, (3, 3))
    Mi, o = _carve(buf, o, (3, 3))
    H, o = _carve(buf, o, (6, 6))
    g, o = _carve(buf, o, (6,))
    Hp, o = _carve(buf, o, (6, 6))
    work, o = _carve(buf, o, (6, 6))
    lam, o = _carve(buf, o, (6,))
    Q, o = _carve(buf, o, (6, 6))
    q, o = _carve(buf, o, (6,))
    tmp, o = _carve(buf, o, (6,))
    Ph, o = _carve(buf, o, (n2, 6))
    U, o = _carve(buf, o, (n2, 6))
    t, o = _carve(buf, o, (6, n2))
    Jd, o = _carve(buf, o, (n, 6, n2))
    rV, o = _carve(buf, o, (6,))
    h, o = _carve(buf, o, (6,))
    hw, o = _carve(buf, o, (6,))
    dd, o = _carve(buf, o, (3,))
    dn, o = _carve(buf, o, (3,))
    ws3, o = _carve(buf, o, (4, 3, 3))
    return (J3, S3, E3, P, PA, Bp, T, Psi, B, M, Mi, H, g, Hp, work, lam, Q, q, tmp, Ph, U, t, Jd, rV, h, hw, dd, dn, ws3)


@_jit
def subset_costs_kernel(Hf, gf, cf, members, nfree, sigma2, energy, chi_tab, min_inc, rtol):
    """The compiled per-sample part of :func:`kincontact.presence.classify_fingers` (for the equality test):
    ``(left out by the leave-one-out test (n,), its statistics (n,), joining statistics (n,), their dof (n,))``.
    ``chi_tab[k]``: the chi-square threshold with ``max(k, 1)`` degrees of freedom."""
    n = Hf.shape[0]
    size = 1 << n
    memo_c = np.empty(size)
    memo_r = np.empty(size, dtype=np.int64)
    memo_ok = np.zeros(size, dtype=np.bool_)
    bad = np.zeros(n, dtype=np.bool_)
    stat = np.zeros(n)
    a = np.zeros(n)
    dof = np.zeros(n, dtype=np.int64)
    classify_kernel(Hf, gf, cf, members, nfree, sigma2, energy, chi_tab, min_inc, rtol, memo_c, memo_r, memo_ok, np.empty((6, 6)),
                    np.empty(6), np.zeros(n, dtype=np.bool_), np.zeros(n), np.zeros(n), bad, stat, a, dof)
    return bad, stat, a, dof


@_inl
def _predict_size(n, N):
    """The length of the scratch buffer of :func:`_predict` (the sizes it carves, summed)."""
    return 164 + 10 * n + N * N


@_jit
def _predict(dt, s, P, kappa, rel, incon, ctype, skind, spar, sizes, kmap, nk, cfg, buf):
    """``Observer._predict``: the dynamic step over ``dt`` seconds, in place on ``s``, ``P``. ``buf``: scratch
    (:func:`_predict_size`)."""
    n = s.shape[0]
    n2 = 2 * n
    N = P.shape[0]
    o = 0
    c, o = _carve(buf, o, (3,))
    nrm, o = _carve(buf, o, (3,))
    dc, o = _carve(buf, o, (3, 2))
    dn, o = _carve(buf, o, (3, 2))
    J3, o = _carve(buf, o, (3, 3))
    S, o = _carve(buf, o, (3, 3))
    E3, o = _carve(buf, o, (3, 2))
    Pt, o = _carve(buf, o, (3, 3))
    Ainv, o = _carve(buf, o, (3, 3))
    Tn, o = _carve(buf, o, (3, 2))
    Eo, o = _carve(buf, o, (3, 2))
    En, o = _carve(buf, o, (3, 2))
    Hm, o = _carve(buf, o, (3, 3))
    Fb, o = _carve(buf, o, (n, 2, 2))
    dk, o = _carve(buf, o, (n, 2))
    q, o = _carve(buf, o, (n,))
    s_new, o = _carve(buf, o, (n, 3))
    v11, o = _carve(buf, o, (11, 3))
    w_tip, vr, v_tip, rhs, un = v11[0], v11[1], v11[2], v11[3], v11[4]
    tmp, cdot, cn, vt, dcdk, dsdk = v11[5], v11[6], v11[7], v11[8], v11[9], v11[10]
    K, o = _carve(buf, o, (2, 2))
    Kp, o = _carve(buf, o, (2, 2))
    ws3, o = _carve(buf, o, (4, 3, 3))
    FP, o = _carve(buf, o, (N, N))
    rcond = cfg[C_CURV_RCOND]
    for i in range(n):
        surface_ws_kernel(skind[i], spar[i], s[i], c, nrm, dc, dn, True, J3, S, E3, ws3)
        kf = kappa[kmap[i]] if nk else kappa[0]
        for a in range(3):
            for b in range(3):
                Pt[a, b] = (1.0 if a == b else 0.0) - nrm[a] * nrm[b]
        Rm = rel[i, 6:15]
        for a in range(3):  # R^T w_rel, R^T v_rel (R row-major in rel[i, 6:])
            w_tip[a] = Rm[a] * rel[i, 0] + Rm[3 + a] * rel[i, 1] + Rm[6 + a] * rel[i, 2]
            vr[a] = Rm[a] * rel[i, 3] + Rm[3 + a] * rel[i, 4] + Rm[6 + a] * rel[i, 5]
        slide = 1.0 if ctype[i] == CT_SLIDING else 0.0
        for a in range(3):
            v_tip[a] = (Pt[a, 0] * vr[0] + Pt[a, 1] * vr[1] + Pt[a, 2] * vr[2]) * slide
        rhs[0] = w_tip[1] * nrm[2] - w_tip[2] * nrm[1] + kf * v_tip[0]
        rhs[1] = w_tip[2] * nrm[0] - w_tip[0] * nrm[2] + kf * v_tip[1]
        rhs[2] = w_tip[0] * nrm[1] - w_tip[1] * nrm[0] + kf * v_tip[2]
        # contact.relative_curvature_pinv(S_f, κ P_t, n): least-norm inverse on the tangent plane
        nn = np.sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2])
        for a in range(3):
            un[a] = nrm[a] / nn
        tangent_basis_kernel(un, Tn)
        for a in range(3):
            for b in range(3):
                Hm[a, b] = S[a, b] + kf * Pt[a, b]
        for a in range(2):
            for b in range(2):
                acc = 0.0
                for k in range(3):
                    for kk in range(3):
                        acc += Tn[k, a] * Hm[k, kk] * Tn[kk, b]
                K[a, b] = acc
        ka, kd = K[0, 0], K[1, 1]
        kb = 0.5 * (K[0, 1] + K[1, 0])
        mean = 0.5 * (ka + kd)
        rad = np.hypot(0.5 * (ka - kd), kb)
        big = mean + rad if mean >= 0 else mean - rad
        small = mean - rad if mean >= 0 else mean + rad
        Kp[0, 0] = Kp[0, 1] = Kp[1, 0] = Kp[1, 1] = 0.0
        if abs(small) > rcond * abs(big):
            det = ka * kd - kb * kb
            Kp[0, 0], Kp[0, 1], Kp[1, 0], Kp[1, 1] = kd / det, -kb / det, -kb / det, ka / det
        elif abs(big) > 0:
            Kp[0, 0] = (ka - small) / (big - small) / big
            Kp[0, 1] = kb / (big - small) / big
            Kp[1, 0] = kb / (big - small) / big
            Kp[1, 1] = (kd - small) / (big - small) / big
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for x in range(2):
                    for y in range(2):
                        acc += Tn[a, x] * Kp[x, y] * Tn[b, y]
                Ainv[a, b] = acc
        ic = incon[i]
        for a in range(3):
            tmp[a] = Ainv[a, 0] * rhs[0] + Ainv[a, 1] * rhs[1] + Ainv[a, 2] * rhs[2]
        for a in range(3):
            cdot[a] = (Pt[a, 0] * tmp[0] + Pt[a, 1] * tmp[1] + Pt[a, 2] * tmp[2]) * ic
        for a in range(3):
            cn[a] = c[a] + cdot[a] * dt
        rn = np.sqrt(cn[0] * cn[0] + cn[1] * cn[1] + cn[2] * cn[2])
        for a in range(3):
            s_new[i, a] = cn[a] / rn
        for a in range(3):
            vt[a] = v_tip[a] - cdot[a]
        for a in range(3):
            tmp[a] = Ainv[a, 0] * vt[0] + Ainv[a, 1] * vt[1] + Ainv[a, 2] * vt[2]
        for a in range(3):
            dcdk[a] = (Pt[a, 0] * tmp[0] + Pt[a, 1] * tmp[1] + Pt[a, 2] * tmp[2]) * dt
        sd = s_new[i, 0] * dcdk[0] + s_new[i, 1] * dcdk[1] + s_new[i, 2] * dcdk[2]
        for a in range(3):
            dsdk[a] = (dcdk[a] - s_new[i, a] * sd) / rn
        tangent_basis_kernel(s_new[i], En)
        tangent_basis_kernel(s[i], Eo)
        for a in range(2):
            for b in range(2):
                Fb[i, a, b] = En[0, a] * Eo[0, b] + En[1, a] * Eo[1, b] + En[2, a] * Eo[2, b]
            dk[i, a] = (En[0, a] * dsdk[0] + En[1, a] * dsdk[1] + En[2, a] * dsdk[2]) * ic
        rate = np.sqrt(cdot[0] * cdot[0] + cdot[1] * cdot[1] + cdot[2] * cdot[2])
        x = cfg[C_RATE_UNC] * rate * dt / sizes[i]
        q[i] = cfg[C_PROCESS] ** 2 * dt + x * x + (1.0 - ic) * (10 * cfg[C_PROCESS]) ** 2 * dt
    # P <- F P F^T + Q with F = [blockdiag(F_i), dk columns; 0, I]
    for i in range(n):
        for a in range(2):
            r = 2 * i + a
            for col in range(N):
                acc = Fb[i, a, 0] * P[2 * i, col] + Fb[i, a, 1] * P[2 * i + 1, col]
                if nk:
                    acc += dk[i, a] * P[n2 + kmap[i], col]
                FP[r, col] = acc
    for r in range(n2, N):
        for col in range(N):
            FP[r, col] = P[r, col]
    for r in range(N):
        for i in range(n):
            for a in range(2):
                acc = FP[r, 2 * i] * Fb[i, a, 0] + FP[r, 2 * i + 1] * Fb[i, a, 1]
                if nk:
                    acc += FP[r, n2 + kmap[i]] * dk[i, a]
                P[r, 2 * i + a] = acc
        for col in range(n2, N):
            P[r, col] = FP[r, col]
    for i in range(n):
        P[2 * i, 2 * i] += q[i]
        P[2 * i + 1, 2 * i + 1] += q[i]
    for r in range(n2, N):
        P[r, r] += cfg[C_KAPPA_PROCESS] ** 2 * dt
    for i in range(n):
        if incon[i] != 0.0:
            for a in range(3):
                s[i, a] = s_new[i, a]


@_inl
def _chi_terms(cost, JtJ, Jte, sigma2, Lam, s_x, s_pred, E_pred, Tb, dvec, H, g, LT, Es, Ld):
    """The normal equations ``(f, g, H)`` of ``f = cost/(2σ²) + ½ dᵀΛd`` at ``s_x`` (solver.Prior with the local
    coordinates ``d = E_predᵀ (s − s_pred)``, ``D = T = blockdiag(E_predᵀ E(s))``); fills ``Tb``, ``dvec``.
    ``LT (2n, 2n)``, ``Es (3, 2)``, ``Ld (2n,)``: scratch."""
    n = s_x.shape[0]
    n2 = 2 * n
    for i in range(n):
        tangent_basis_kernel(s_x[i], Es)
        for a in range(2):
            acc = 0.0
            for k in range(3):
                acc += E_pred[i, k, a] * (s_x[i, k] - s_pred[i, k])
            dvec[2 * i + a] = acc
            for b in range(2):
                Tb[i, a, b] = E_pred[i, 0, a] * Es[0, b] + E_pred[i, 1, a] * Es[1, b] + E_pred[i, 2, a] * Es[2, b]
    fp = 0.0
    for r in range(n2):
        acc = 0.0
        for c in range(n2):
            acc += Lam[r, c] * dvec[c]
        Ld[r] = acc
        fp += dvec[r] * acc
    for r in range(n2):  # LT = Λ T
        for i in range(n):
            for b in range(2):
                LT[r, 2 * i + b] = Lam[r, 2 * i] * Tb[i, 0, b] + Lam[r, 2 * i + 1] * Tb[i, 1, b]
    for i in range(n):
        for a in range(2):
            r = 2 * i + a
            for c in range(n2):
                H[r, c] = JtJ[r, c] / sigma2 + (Tb[i, 0, a] * LT[2 * i, c] + Tb[i, 1, a] * LT[2 * i + 1, c])
            g[r] = Jte[r] / sigma2 + (Tb[i, 0, a] * Ld[2 * i] + Tb[i, 1, a] * Ld[2 * i + 1])
    return 0.5 * cost / sigma2 + 0.5 * fp


@_inl
def _all_finite(f, g, H, k):
    ok = np.isfinite(f)
    for r in range(k):
        ok = ok and np.isfinite(g[r])
        for c in range(k):
            ok = ok and np.isfinite(H[r, c])
    return ok


@_jit
def _lm_cycle(R, A, W, z, mask, ctype, kf, skind, spar, rank_rtol, shift_rtol, c_tip, n_tip, dc_tip, dn_tip, d, nw, e, V, w, Hf, gf,
              cf, JtJ, Jte, sc, sigma2, Lam, s_pred, E_pred, Tb, dvec, Hs, gs, fs, s_x, costs, cfg, out, M, Lc, step, rhs, Es, LT, Ld):
    """:func:`kincontact.solver.minimize` (form "normal", the prior of :func:`_chi_terms`, block 2, default scale) from
    the evaluation in slot 0; two slots (current, trial) of every per-point array. Returns the status code and
    writes ``out = (slot of the final point, iterations)``. ``M, Lc, LT (2n, 2n)``, ``step, rhs, Ld (2n,)``, ``Es (3, 2)``:
    scratch."""
    n = s_pred.shape[0]
    n2 = 2 * n
    costs[1] = 0.0
    cur = 0
    out[0], out[1] = 0, 0
    f = fs[0]
    if not _all_finite(f, gs[0], Hs[0], n2):
        return LM_NON_FINITE
    ref = max(f, _TINY)
    lam = cfg[C_DAMPING_INIT]
    nu = 2.0
    g0 = gs[0]
    gnorm = 0.0
    for r in range(n2):
        gnorm += g0[r] * g0[r]
    gnorm = np.sqrt(gnorm)
    if f <= cfg[C_ZERO_RTOL] * ref:
        return LM_ZERO_COST
    if gnorm <= cfg[C_GRAD_TOL] * ref:
        return LM_GRAD_TOL
    status = LM_MAX_ITER
    max_iter = int(cfg[C_MAX_ITER])
    it = 0
    while it < max_iter:
        it += 1
        H, g = Hs[cur], gs[cur]
        tr = 0.0
        for r in range(n2):
            tr += H[r, r]
        dm = max(tr / n2, _TINY)
        for r in range(n2):
            for c in range(n2):
                M[r, c] = H[r, c]
            M[r, r] += lam * dm
            rhs[r] = -g[r]
        _spd_solve(M, rhs, step, Lc, n2)
        snorm = 0.0
        for i in range(n):
            snorm = max(snorm, np.sqrt(step[2 * i] ** 2 + step[2 * i + 1] ** 2))
        if not np.isnan(cfg[C_MAX_STEP]) and snorm > cfg[C_MAX_STEP]:
            for r in range(n2):
                step[r] *= cfg[C_MAX_STEP] / snorm
            snorm = cfg[C_MAX_STEP]
        t_ = 1 - cur
        sc_cur, st = s_x[cur], s_x[t_]
        for i in range(n):  # measure.retract
            tangent_basis_kernel(sc_cur[i], Es)
            nn = 0.0
            for k in range(3):
                st[i, k] = sc_cur[i, k] + (Es[k, 0] * step[2 * i] + Es[k, 1] * step[2 * i + 1])
                nn += st[i, k] * st[i, k]
            nn = np.sqrt(nn)
            for k in range(3):
                st[i, k] /= nn
        costs[t_] = _eval1(R, A, W, z, mask, ctype, kf, skind, spar, st, True, rank_rtol, shift_rtol, c_tip[t_], n_tip[t_], dc_tip[t_],
                           dn_tip[t_], d[t_], nw[t_], e[t_], V[t_], w[t_], Hf[t_], gf[t_], cf[t_], JtJ[t_], Jte[t_], sc)
        f_try = _chi_terms(costs[t_], JtJ[t_], Jte[t_], sigma2, Lam, st, s_pred, E_pred, Tb[t_], dvec[t_], Hs[t_], gs[t_], LT, Es, Ld)
        fs[t_] = f_try
        gstep = 0.0
        sHs = 0.0
        for r in range(n2):
            gstep += g[r] * step[r]
            acc = 0.0
            for c in range(n2):
                acc += H[r, c] * step[c]
            sHs += step[r] * acc
        pred = -(gstep + 0.5 * sHs)
        finite = _all_finite(f_try, gs[t_], Hs[t_], n2)
        gain = (f - f_try) / max(pred, 1e-300) if finite else np.nan
        ok = False
        gn_try = 0.0
        if finite:
            gn_try = 0.0
            for r in range(n2):
                gn_try += gs[t_][r] ** 2
            gn_try = np.sqrt(gn_try)
            ok = f_try < f or (f_try <= f * (1 + 64 * _EPS) and gn_try < 0.5 * gnorm)
        if ok:
            rel = abs(f - f_try) / max(f, 1e-300)
            cur = t_
            f = f_try
            gnorm = gn_try
            x = 2.0 * min(gain, 2.0) - 1.0
            lam *= max(1.0 / 3.0, 1.0 - x * x * x)
            nu = 2.0
            if f <= cfg[C_ZERO_RTOL] * ref:
                status = LM_ZERO_COST
            elif snorm < cfg[C_STEP_TOL]:
                status = LM_STEP_TOL
            elif rel < cfg[C_COST_TOL]:
                status = LM_COST_TOL
            elif gnorm < cfg[C_GRAD_TOL] * ref:
                status = LM_GRAD_TOL
        else:
            lam *= nu
            nu *= 2.0
            if snorm < cfg[C_STEP_TOL]:
                status = LM_NO_IMPROVEMENT
            elif lam > cfg[C_MAX_DAMPING]:
                status = LM_DAMPING_OVERFLOW
        if status != LM_MAX_ITER:
            break
    out[0], out[1] = cur, it
    return status




@_inl  # inlined into the cycle: as a compiled call, returning its ~70 views cost ~3.7 µs of a 3-finger cycle
def _views(wk, iwk, bwk, n, N):
    """The cycle's work arrays for ``n`` fingers and ``N`` states: views into the float, int64 and bool buffers of
    :func:`work_arrays` (made once per observer; an allocation in the cycle costs ~50 ns, and there were a
    hundred), and the lengths used of each. Entries no cycle writes stay zero; what a cycle accumulates into,
    :func:`cycle_kernel` zeroes itself."""
    n2 = 2 * n
    nkk = N - n2
    size = 1 << n
    o = 0
    W, o = _carve(wk, o, (n, 6, 6))
    A, o = _carve(wk, o, (n, 6, 6))
    z, o = _carve(wk, o, (n, 6))
    energy_f, o = _carve(wk, o, (n,))
    cen, o = _carve(wk, o, (3,))
    X, o = _carve(wk, o, (6, 6))
    wsw, o = _carve(wk, o, (4, 6, 6))
    sbuf, o = _carve(wk, o, (_scratch_size(n),))
    pbuf, o = _carve(wk, o, (_predict_size(n, N),))
    mask, o = _carve(wk, o, (n,))
    c_tip, o = _carve(wk, o, (2, n, 3))
    n_tip, o = _carve(wk, o, (2, n, 3))
    dc_tip, o = _carve(wk, o, (2, n, 3, 2))
    dn_tip, o = _carve(wk, o, (2, n, 3, 2))
    d, o = _carve(wk, o, (2, n, 3))
    nw, o = _carve(wk, o, (2, n, 3))
    e, o = _carve(wk, o, (2, n, 6))
    V, o = _carve(wk, o, (2, 6))
    w, o = _carve(wk, o, (2, n, 3))
    Hf, o = _carve(wk, o, (2, n, 6, 6))
    gf, o = _carve(wk, o, (2, n, 6))
    cf, o = _carve(wk, o, (2, n))
    JtJ, o = _carve(wk, o, (2, n2, n2))
    Jte, o = _carve(wk, o, (2, n2))
    costs, o = _carve(wk, o, (2,))
    s_pred, o = _carve(wk, o, (n, 3))
    Pp, o = _carve(wk, o, (n2, n2))
    memo_c, o = _carve(wk, o, (size,))
    stat, o = _carve(wk, o, (n,))
    a_join, o = _carve(wk, o, (n,))
    Hc, o = _carve(wk, o, (6, 6))
    gc, o = _carve(wk, o, (6,))
    st, o = _carve(wk, o, (n,))
    thr, o = _carve(wk, o, (n,))
    Lm, o = _carve(wk, o, (n2, n2))
    E_pred, o = _carve(wk, o, (n, 3, 2))
    Lam, o = _carve(wk, o, (n2, n2))
    Tb, o = _carve(wk, o, (2, n, 2, 2))
    dvec, o = _carve(wk, o, (2, n2))
    Hs, o = _carve(wk, o, (2, n2, n2))
    gs, o = _carve(wk, o, (2, n2))
    fs, o = _carve(wk, o, (2,))
    s_x, o = _carve(wk, o, (2, n, 3))
    Pdd, o = _carve(wk, o, (n2, n2))
    K, o = _carve(wk, o, (nkk, n2))
    TP, o = _carve(wk, o, (n2, n2))
    Ppc, o = _carve(wk, o, (n2, n2))
    KP, o = _carve(wk, o, (nkk, n2))
    Pkk, o = _carve(wk, o, (nkk, nkk))
    Pkd, o = _carve(wk, o, (nkk, n2))
    v_o, o = _carve(wk, o, (3,))
    cw, o = _carve(wk, o, (n, 3))
    M, o = _carve(wk, o, (n2, n2))
    Lc, o = _carve(wk, o, (n2, n2))
    LT, o = _carve(wk, o, (n2, n2))
    step, o = _carve(wk, o, (n2,))
    rhs, o = _carve(wk, o, (n2,))
    Ld, o = _carve(wk, o, (n2,))
    Es, o = _carve(wk, o, (3, 2))
    oi = 0
    kf, oi = _carve(iwk, oi, (n,))
    memo_r, oi = _carve(iwk, oi, (size,))
    dof_join, oi = _carve(iwk, oi, (n,))
    lm_out, oi = _carve(iwk, oi, (2,))
    ob = 0
    memo_ok, ob = _carve(bwk, ob, (size,))
    members, ob = _carve(bwk, ob, (n,))
    bad, ob = _carve(bwk, ob, (n,))
    sig, ob = _carve(bwk, ob, (n,))
    return ((W, A, z, energy_f, cen, X, wsw, sbuf, pbuf, mask, c_tip, n_tip, dc_tip, dn_tip, d, nw, e, V, w, Hf, gf, cf, JtJ, Jte, costs,
             s_pred, Pp, memo_c, stat, a_join, Hc, gc, st, thr, Lm, E_pred, Lam, Tb, dvec, Hs, gs, fs, s_x, Pdd, K, TP, Ppc, KP, Pkk, Pkd,
             v_o, cw, M, Lc, LT, step, rhs, Ld, Es), (kf, memo_r, dof_join, lm_out), (memo_ok, members, bad, sig), (o, oi, ob))


@_jit
def _work_sizes(n, N):
    """The lengths of the three buffers :func:`_views` carves (run on buffers long enough for any carve)."""
    big = 40 * N * N + 1000 * n + 2 * (1 << n) + 4000
    return _views(np.empty(big), np.empty(big, dtype=np.int64), np.empty(big, dtype=np.bool_), n, N)[3]


def work_arrays(n: int, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The work buffers of :func:`cycle_kernel` for ``n`` fingers and ``N`` states (float64, int64, bool; zeroed)."""
    of, oi, ob = _work_sizes(n, N)
    return np.zeros(of), np.zeros(oi, dtype=np.int64), np.zeros(ob, dtype=np.bool_)


def _state_shapes(n: int, nk: int) -> tuple:
    """The float state buffer of :func:`cycle_kernel` in order, ``(name, shape)``, for ``n`` fingers and ``nk`` curvature
    states (:func:`_state` carves the same)."""
    N = 2 * n + nk
    return (("cfg", (CFG_SIZE,)), ("geom", (n, 4)), ("s", (n, 3)), ("P", (N, N)), ("kappa", (max(nk, 1),)), ("rel", (n, 15)),
            ("flt", (4,)), ("incon", (n,)), ("pin", (n,)))


@_inl
def _state(fst, ist, n):
    """The views of :func:`_state_shapes` into ``fst``, then ``codes (4, n)`` and ``ring_i (2,)`` into ``ist``."""
    cfg, o = _carve(fst, 0, (CFG_SIZE,))
    nk = int(cfg[C_NK])
    N = 2 * n + nk
    geom, o = _carve(fst, o, (n, 4))
    s, o = _carve(fst, o, (n, 3))
    P, o = _carve(fst, o, (N, N))
    kappa, o = _carve(fst, o, (max(nk, 1),))
    rel, o = _carve(fst, o, (n, 15))
    flt, o = _carve(fst, o, (4,))
    incon, o = _carve(fst, o, (n,))
    pin, o = _carve(fst, o, (n,))
    codes, oi = _carve(ist, 0, (4, n))
    ring_i, oi = _carve(ist, oi, (2,))
    return cfg, geom, s, P, kappa, rel, flt, incon, pin, codes, ring_i


def state_arrays(n: int, nk: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """The state buffers of :func:`cycle_kernel` (float64, int64; zeroed) for ``n`` fingers and ``nk`` curvature states,
    and their views by name (:func:`_state_shapes`, ``codes``, ``ring_i``): the caller fills the views."""
    shapes = _state_shapes(n, nk)
    fst = np.zeros(sum(math.prod(sh) for _, sh in shapes))
    ist = np.zeros(4 * n + 2, dtype=np.int64)
    views, o = {}, 0
    for name, sh in shapes:
        k = math.prod(sh)
        views[name] = fst[o:o + k].reshape(sh)
        o += k
    views["codes"], views["ring_i"] = ist[:4 * n].reshape(4, n), ist[4 * n:]
    return fst, ist, views


@_jit
def cycle_kernel(t, R, p, tw, cov, has_cov, fst, ist, chi_tab, ring_t, ring_f, ring_dof, wk, iwk, bwk):
    """One observer cycle with the sample at time ``t`` (s), in place on the state (module docstring).

    Sample: ``R (n,3,3)`` world ← tip, ``p (n,3)`` m, ``tw (n,6)`` ``LOCAL_WORLD_ALIGNED`` twists, ``cov (n,6,6)``
    their covariance when ``has_cov``. ``fst``, ``ist``: the scene, settings and state in one float and one int64
    buffer (:func:`state_arrays`, carved by :func:`_state`; one argument each instead of eleven, since every array
    argument costs the call ~60 ns of unboxing). Scene and settings: ``codes (4, n)`` int64 (contact codes, surface
    kinds, free components, curvature state of each finger), ``geom (n, 4)`` (surface parameters, surface size m),
    ``cfg (CFG_SIZE,)``, ``chi_tab[k]`` the chi-square threshold with ``max(k, 1)`` dof. State: ``s (n,3)``,
    ``P (N,N)``, ``kappa``, ``rel (n, 15)`` (relative twist ω, v and tip rotation of the last cycle), ``flt``
    (previous time, σ² (NaN: none yet), whether ``rel`` is set, whether a time is set), ``incon (n,)`` (1: the
    finger took part in the last estimate), ``pin (n,)`` presence verdict, the presence ring buffer (``ring_t``,
    ``ring_f``, ``ring_dof`` and ``ring_i`` in ``ist``). ``wk, iwk, bwk``: the work buffers (:func:`work_arrays`).

    Returns ``(status, iterations, lm status, χ², values, flags, σ²)``: ``values`` the estimate's arrays one
    after the other (:data:`OUT_LAYOUT`), ``flags (2n,)`` consistent, in contact; ``status`` 0: done, 1: the twist
    covariance is not positive semidefinite (nothing after the dynamic step was done), 2: done, and the presence
    ring buffer is full (the caller grows it before the next cycle).
    """
    n = R.shape[0]
    n2 = 2 * n
    cfg, geom, s, P, kappa, rel, flt, incon, pin, codes, ring_i = _state(fst, ist, n)
    N = P.shape[0]
    nk = int(cfg[C_NK])
    ctype, skind, nfree, kmap = codes[0], codes[1], codes[2], codes[3]
    spar = geom[:, :3]
    sizes = geom[:, 3]
    fv, iv, bv, _sizes = _views(wk, iwk, bwk, n, N)
    (W, A, z, energy_f, cen, X, wsw, sbuf, pbuf, mask, c_tip, n_tip, dc_tip, dn_tip, d, nw, e, V, w, Hf, gf, cf, JtJ, Jte, costs,
     s_pred, Pp, memo_c, stat, a_join, Hc, gc, st, thr, Lm, E_pred, Lam, Tb, dvec, Hs, gs, fs, s_x, Pdd, K, TP, Ppc, KP, Pkk, Pkd, v_o,
     cw, M, Lc, LT, step, rhs, Ld, Es) = fv
    kf, memo_r, dof_join, lm_out = iv
    memo_ok, members, bad, sig = bv
    if flt[3] != 0.0:
        dt = t - flt[0]
        if flt[2] != 0.0 and dt > 0:
            _predict(dt, s, P, kappa, rel, incon, ctype, skind, spar, sizes, kmap, nk, cfg, pbuf)
    flt[0] = t
    flt[3] = 1.0

    # the sample's problem (measure.Problem.build): whitening, centroid, A = W X, z = W V
    L = cfg[C_L]
    if has_cov:
        for i in range(n):
            if not _whiten(cov[i], L, cfg[C_COV_FLOOR], W[i], wsw):
                return 1, 0, 0, 0.0, np.zeros(25 * n + 6), np.zeros(2 * n, dtype=np.bool_), 0.0
    else:
        for i in range(n):
            for a in range(6):
                for b in range(6):
                    W[i, a, b] = 0.0
                W[i, a, a] = 1.0 / L if a < 3 else 1.0
    for a in range(3):
        cen[a] = 0.0
    for i in range(n):
        for a in range(3):
            cen[a] += p[i, a]
    for a in range(3):
        cen[a] /= n
    energy = 0.0
    for a in range(6):
        for b in range(6):
            X[a, b] = 1.0 if a == b else 0.0
    for i in range(n):
        r0, r1, r2 = p[i, 0] - cen[0], p[i, 1] - cen[1], p[i, 2] - cen[2]
        X[0, 4], X[0, 5] = r2, -r1  # -skew(r)
        X[1, 3], X[1, 5] = -r2, r0
        X[2, 3], X[2, 4] = r1, -r0
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for k in range(6):
                    acc += W[i, a, k] * X[k, b]
                A[i, a, b] = acc
            acc = 0.0
            for k in range(6):
                acc += W[i, a, k] * tw[i, k]
            z[i, a] = acc
        energy_f[i] = 0.0
        for a in range(6):
            energy_f[i] += z[i, a] * z[i, a]
        energy += energy_f[i]

    # σ² (Observer._noise)
    if not np.isnan(cfg[C_MEAS_STD]):
        sigma2 = cfg[C_MEAS_STD] ** 2
    elif has_cov:
        sigma2 = 1.0
    else:
        floor = max(cfg[C_MIN_REL_STD] ** 2 * energy / (6 * n), 1e-300)
        sigma2 = floor if np.isnan(flt[1]) else max(flt[1], floor)

    for i in range(n):
        kf[i] = 3 if ctype[i] == CT_ROLLING_TWIST else 2
    rank_rtol, shift_rtol = cfg[C_RANK_RTOL], cfg[C_SHIFT_RTOL]
    sc = _scratch(sbuf, n)
    for i in range(n):
        mask[i] = 1.0
    # two evaluation slots (c_tip, ..., Jte: the current point (with Jacobian) and a trial point)
    for i in range(n):
        for k in range(3):
            s_pred[i, k] = s[i, k]
    for r in range(n2):
        for c in range(n2):
            Pp[r, c] = P[r, c]
    # consistency is judged at the prediction, before the data can pull the estimate
    cost0 = _eval1(R, A, W, z, mask, ctype, kf, skind, spar, s_pred, True, rank_rtol, shift_rtol, c_tip[0], n_tip[0], dc_tip[0],
                   dn_tip[0], d[0], nw[0], e[0], V[0], w[0], Hf[0], gf[0], cf[0], JtJ[0], Jte[0], sc)
    for b in range(1 << n):
        memo_ok[b] = False
    for i in range(n):
        members[i] = pin[i] != 0.0
    classify_kernel(Hf[0], gf[0], cf[0], members, nfree, sigma2, energy_f, chi_tab, cfg[C_MIN_INC], rank_rtol, memo_c, memo_r, memo_ok,
                    Hc, gc, sig, st, thr, bad, stat, a_join, dof_join)
    # the consistent fingers' cost per dof, needed only by the peer comparison (presence_ratio > 0)
    scale = 1.0
    if cfg[C_PRESENCE_RATIO] > 0.0:
        scale = peer_scale_kernel(bad, Hf[0], gf[0], cf[0], nfree, sigma2, memo_c, memo_r, memo_ok, Hc, gc, rank_rtol)
    pooled_presence_kernel(t, a_join, dof_join, sigma2, energy_f, scale, cfg[C_SPAN], cfg[C_MIN_INC], cfg[C_PRESENCE_RATIO], chi_tab, pin,
                           ring_t, ring_f, ring_dof,
                           ring_i)
    any_bad = False
    for i in range(n):
        if not members[i]:
            stat[i] = a_join[i]
        bad[i] = bad[i] or pin[i] == 0.0
        any_bad = any_bad or bad[i]
    if any_bad:
        for i in range(n):
            mask[i] = 0.0 if bad[i] else 1.0
        # the masked evaluation at the same point from the blocks just computed (the same numbers, no surfaces or fingers)
        _remask(mask, Hf[0], gf[0], cf[0], sc)
        cost0 = _solve1(R, A, W, z, ctype, kf, True, shift_rtol, dc_tip[0], dn_tip[0], d[0], nw[0], e[0], V[0], w[0], Hf[0], gf[0],
                        JtJ[0], Jte[0], sc)

    # ---- Levenberg–Marquardt on f = cost/(2σ²) + ½|d|²_Λ: kincontact.solver.minimize, step for step ----
    for i in range(n):
        tangent_basis_kernel(s_pred[i], E_pred[i])
    _spd_inv(Pp, Lam, Lm, n2)
    cur = 0  # the slot holding the current point's evaluation; per slot Tb: T = blockdiag(E_predᵀ E(s)), dvec: d = E_predᵀ (s - s_pred)
    for i in range(n):
        for k in range(3):
            s_x[0, i, k] = s_pred[i, k]
    costs[0] = cost0
    fs[0] = _chi_terms(cost0, JtJ[0], Jte[0], sigma2, Lam, s_x[0], s_pred, E_pred, Tb[0], dvec[0], Hs[0], gs[0], Lm, Es, Ld)
    lm_status = _lm_cycle(R, A, W, z, mask, ctype, kf, skind, spar, rank_rtol, shift_rtol, c_tip, n_tip, dc_tip, dn_tip, d, nw, e, V,
                          w, Hf, gf, cf, JtJ, Jte, sc, sigma2, Lam, s_pred, E_pred, Tb, dvec, Hs, gs, fs, s_x, costs, cfg, lm_out, M, Lc,
                          step, rhs, Es, LT, Ld)
    cur = lm_out[0]
    iters = lm_out[1]
    cost = costs[cur]
    s_cur = s_x[cur]
    # posterior covariance of δ: the inverse of the final point's Gauss–Newton Hessian
    if lm_status == LM_NON_FINITE:  # nothing learnt from this sample
        for r in range(n2):
            for c in range(n2):
                Pdd[r, c] = Pp[r, c]
    else:
        _spd_inv(Hs[cur], Pdd, Lm, n2)
    for r in range(n2):
        for c in range(r + 1, n2):
            avg = 0.5 * (Pdd[r, c] + Pdd[c, r])
            Pdd[r, c] = avg
            Pdd[c, r] = avg
    Tf = Tb[cur]
    dv = dvec[cur]

    # ---- posterior with the curvature states (Observer._posterior) ----
    if nk:
        nkk = N - n2
        for r in range(nkk):
            for c in range(n2):
                acc = 0.0
                for k in range(n2):
                    acc += P[n2 + r, k] * Lam[k, c]
                K[r, c] = acc
        for r in range(nkk):
            acc = 0.0
            for c in range(n2):
                acc += K[r, c] * dv[c]
            kappa[r] = min(max(kappa[r] + acc, 0.0), cfg[C_KAPPA_MAX])
        # T Pdd Tᵀ
        for i in range(n):
            for a in range(2):
                for c in range(n2):
                    TP[2 * i + a, c] = Tf[i, a, 0] * Pdd[2 * i, c] + Tf[i, a, 1] * Pdd[2 * i + 1, c]
        for r in range(n2):
            for i in range(n):
                for a in range(2):
                    Ppc[r, 2 * i + a] = TP[r, 2 * i] * Tf[i, a, 0] + TP[r, 2 * i + 1] * Tf[i, a, 1]
        for r in range(nkk):
            for c in range(n2):
                acc = 0.0
                for k in range(n2):
                    acc += K[r, k] * Ppc[k, c]
                KP[r, c] = acc
        for r in range(nkk):
            for c in range(nkk):
                a1 = 0.0
                a2 = 0.0
                for k in range(n2):
                    a1 += K[r, k] * P[n2 + c, k]
                    a2 += KP[r, k] * K[c, k]
                Pkk[r, c] = P[n2 + r, n2 + c] - a1 + a2
        # Pkd_new = K Ppc inv(T)ᵀ, inv(T) block by block
        for i in range(n):
            t00, t01, t10, t11 = Tf[i, 0, 0], Tf[i, 0, 1], Tf[i, 1, 0], Tf[i, 1, 1]
            det = t00 * t11 - t01 * t10
            i00, i01, i10, i11 = t11 / det, -t01 / det, -t10 / det, t00 / det
            for r in range(nkk):
                x0, x1 = KP[r, 2 * i], KP[r, 2 * i + 1]
                Pkd[r, 2 * i] = x0 * i00 + x1 * i01
                Pkd[r, 2 * i + 1] = x0 * i10 + x1 * i11
        for r in range(n2):
            for c in range(n2):
                P[r, c] = Pdd[r, c]
        for r in range(nkk):
            for c in range(n2):
                P[n2 + r, c] = Pkd[r, c]
                P[c, n2 + r] = Pkd[r, c]
            for c in range(nkk):
                P[n2 + r, n2 + c] = 0.5 * (Pkk[r, c] + Pkk[c, r])
    else:
        for r in range(n2):
            for c in range(n2):
                P[r, c] = Pdd[r, c]
    for i in range(n):
        for k in range(3):
            s[i, k] = s_cur[i, k]
        incon[i] = 0.0 if bad[i] else 1.0

    # online noise (Observer._learn_noise)
    if not has_cov and np.isnan(cfg[C_MEAS_STD]):
        kk = 0
        good = 0
        for i in range(n):
            if not bad[i]:
                kk += nfree[i]
                good += 1
        dim = 6 * good - kk - 6
        if dim > 0:
            est = cost / dim
            al = 1.0 / cfg[C_NOISE_MEMORY]
            flt[1] = est if np.isnan(flt[1]) else (1 - al) * flt[1] + al * est

    # ---- output (eq. 10) and what the next dynamic step needs ----
    Vc = V[cur]
    w_o = Vc[3:]
    v_o[0] = Vc[0] - (w_o[1] * cen[2] - w_o[2] * cen[1])
    v_o[1] = Vc[1] - (w_o[2] * cen[0] - w_o[0] * cen[2])
    v_o[2] = Vc[2] - (w_o[0] * cen[1] - w_o[1] * cen[0])
    ct_out = c_tip[cur]
    nw_out = nw[cur]
    for i in range(n):
        for a in range(3):
            cw[i, a] = p[i, a] + R[i, a, 0] * ct_out[i, 0] + R[i, a, 1] * ct_out[i, 1] + R[i, a, 2] * ct_out[i, 2]
        # measure.relative_twists: object − fingertip at the contact point, world axes
        x0, x1, x2 = cw[i, 0] - cen[0], cw[i, 1] - cen[1], cw[i, 2] - cen[2]
        y0, y1, y2 = cw[i, 0] - p[i, 0], cw[i, 1] - p[i, 1], cw[i, 2] - p[i, 2]
        wf0, wf1, wf2 = tw[i, 3], tw[i, 4], tw[i, 5]
        vo0 = Vc[0] + (w_o[1] * x2 - w_o[2] * x1)
        vo1 = Vc[1] + (w_o[2] * x0 - w_o[0] * x2)
        vo2 = Vc[2] + (w_o[0] * x1 - w_o[1] * x0)
        vf0 = tw[i, 0] + (wf1 * y2 - wf2 * y1)
        vf1 = tw[i, 1] + (wf2 * y0 - wf0 * y2)
        vf2 = tw[i, 2] + (wf0 * y1 - wf1 * y0)
        rel[i, 0], rel[i, 1], rel[i, 2] = w_o[0] - wf0, w_o[1] - wf1, w_o[2] - wf2
        rel[i, 3], rel[i, 4], rel[i, 5] = vo0 - vf0, vo1 - vf1, vo2 - vf2
        for a in range(3):
            for b in range(3):
                rel[i, 6 + 3 * a + b] = R[i, a, b]
    flt[2] = 1.0
    # one flat output (OUT_LAYOUT: blocks of n·size values, then the object twist) and the two flag arrays
    fo = np.empty(25 * n + 6)
    flags = np.empty(2 * n, dtype=np.bool_)
    dcf = dc_tip[cur]  # the point's tangent derivatives at the final point s (from its evaluation, with the Jacobian)
    for i in range(n):
        for a in range(3):
            fo[3 * i + a] = s[i, a]  # s
            fo[5 * n + 3 * i + a] = ct_out[i, a]  # contact_point_tip
            fo[8 * n + 3 * i + a] = cw[i, a]  # contact_point_world
            fo[11 * n + 3 * i + a] = nw_out[i, a]  # normal_world
        fo[3 * n + 2 * i] = np.arctan2(s[i, 1], s[i, 0])  # u
        fo[3 * n + 2 * i + 1] = np.arctan2(np.hypot(s[i, 0], s[i, 1]), s[i, 2])
        for a in range(3):  # point_cov_tip
            for b in range(3):
                acc = 0.0
                for x in range(2):
                    for y in range(2):
                        acc += dcf[i, a, x] * P[2 * i + x, 2 * i + y] * dcf[i, b, y]
                fo[14 * n + 9 * i + 3 * a + b] = acc
        fo[23 * n + i] = stat[i]  # inconsistency
        fo[24 * n + i] = kappa[kmap[i]] if nk else kappa[0]  # curvature
        flags[i] = not bad[i]  # consistent
        flags[n + i] = pin[i] != 0.0  # in_contact
    for a in range(3):
        fo[25 * n + a] = v_o[a]
        fo[25 * n + 3 + a] = w_o[a]
    full = 2 if ring_i[1] >= ring_t.shape[0] else 0
    return full, iters, lm_status, cost / sigma2, fo, flags, sigma2


#: the largest eigenvalue of a small symmetric matrix with entries of order one (overwritten), for the tests
top_eig_kernel = _top_eig
