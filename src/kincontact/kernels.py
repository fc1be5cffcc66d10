"""Compiled (numba) kernels of the inconsistency measure: the per-sample hot path of every estimator.

:func:`evaluate_kernel` is the compiled twin of the numpy reference in :mod:`kincontact.measure`
(``measure.evaluate`` dispatches to it unless ``KINCONTACT_KERNELS=numpy``); :func:`pinv_sym_kernel` is the
rank-revealing pseudo-inverse of small symmetric matrices (cyclic Jacobi). Both take arrays of one fixed
dtype and layout (float64 / int64, C-contiguous, fixed number of axes) so that each compiles exactly once;
numba caches the machine code next to this file (``__pycache__``), so the compile cost is paid once per
machine.

Surfaces are evaluated inside the kernel for the built-in closed forms (sphere, ellipsoid, capsule: a kind
code and three parameters per finger, :func:`surface_codes`); any other surface (e.g. an
:class:`~kincontact.surfaces.ImplicitSurface`) is evaluated by its own numpy methods and handed in as
given geometry (kind ``SURF_GIVEN``). The formulas mirror :mod:`kincontact.surfaces` and
:mod:`kincontact.contact` term by term; ``tests/test_kernels.py`` checks both paths agree.
"""

from __future__ import annotations

import math
import os
from functools import lru_cache
from typing import Any

import numpy as np
from numba import njit, types
from numba.extending import intrinsic
from numba.np.numpy_support import carray

from .contact import ContactType
from .errors import InputError
from .surfaces import Capsule, Ellipsoid, Sphere, Surface

__all__ = [
    "ENV",
    "backend",
    "surface_codes",
    "contact_codes",
    "scene_codes",
    "evaluate_kernel",
    "pinv_sym_kernel",
    "SURF_GIVEN",
    "SURF_SPHERE",
    "SURF_ELLIPSOID",
    "SURF_CAPSULE",
]

#: environment variable selecting the kernels: ``numba`` (default) or ``numpy`` (the reference)
ENV = "KINCONTACT_KERNELS"

SURF_GIVEN, SURF_SPHERE, SURF_ELLIPSOID, SURF_CAPSULE = 0, 1, 2, 3
CT_SLIDING, CT_ROLLING, CT_ROLLING_TWIST = 0, 1, 2
_CT_CODE = {ContactType.SLIDING: CT_SLIDING, ContactType.ROLLING: CT_ROLLING, ContactType.ROLLING_TWIST: CT_ROLLING_TWIST}
_TINY = np.finfo(float).tiny

# one compilation per function (fixed dtypes and layouts), cached on disk; numpy's error model (no
# ZeroDivisionError branches: a division by zero gives inf/nan as in numpy, and less code to compile)
_jit = njit(cache=True, error_model="numpy")
# helpers called per sample and finger are inlined at numba-IR level: a compiled call with array arguments
# costs reference counting per argument, which at m = 1000 samples was a third of the kernel's time
_inl = njit(cache=True, error_model="numpy", inline="always")


_last = ("numba", "numba")  # (raw value, meaning): the variable is read at every call, parsed when it changes


def backend() -> str:
    """The selected kernels, ``"numba"`` (default) or ``"numpy"``, from ``$KINCONTACT_KERNELS`` (read at every call)."""
    global _last
    raw = os.environ.get(ENV, "numba")
    if raw == _last[0]:
        return _last[1]
    v = raw.strip().lower()
    if v in ("numba", "compiled", ""):
        _last = (raw, "numba")
    elif v in ("numpy", "reference"):
        _last = (raw, "numpy")
    else:
        raise InputError(f"{ENV}={raw!r}: expected 'numba' or 'numpy'")
    return _last[1]


def surface_codes(surfaces: list[Surface]) -> tuple[np.ndarray, np.ndarray]:
    """Kind codes ``(n,)`` int64 and parameters ``(n, 3)`` of the surfaces the kernel evaluates itself.

    Sphere ``(radius, 0, 0)``, ellipsoid ``(a, b, c)``, capsule ``(radius, half_length, 0)``; anything else
    (including subclasses, which may override the closed forms) is ``SURF_GIVEN``.
    """
    kind = np.zeros(len(surfaces), dtype=np.int64)
    par = np.zeros((len(surfaces), 3))
    for i, sf in enumerate(surfaces):
        if type(sf) is Sphere:
            kind[i], par[i, 0] = SURF_SPHERE, sf.radius
        elif type(sf) is Ellipsoid:
            kind[i], par[i] = SURF_ELLIPSOID, sf.semi_axes
        elif type(sf) is Capsule:
            kind[i], par[i, 0], par[i, 1] = SURF_CAPSULE, sf.radius, sf.half_length
    return kind, par


def contact_codes(types: list[ContactType]) -> np.ndarray:
    """Contact-type codes ``(n,)`` int64 for the kernel."""
    return np.array([_CT_CODE[ContactType.parse(c)] for c in types], dtype=np.int64)


@lru_cache(maxsize=64)
def scene_codes(surfaces: tuple[Surface, ...], types: tuple[ContactType, ...]):
    """``(contact codes, surface kinds, surface parameters, fingers with SURF_GIVEN, free components per finger)``
    of a scene, computed once per scene (estimators build a problem per sample). The arrays are shared: read only."""
    kind, par = surface_codes(list(surfaces))
    ct = contact_codes(list(types))
    for a in (kind, par, ct):
        a.flags.writeable = False
    return ct, kind, par, np.flatnonzero(kind == SURF_GIVEN), tuple(ContactType.parse(c).n_free for c in types)


# ---- small dense helpers (fixed sizes, no allocation) -------------------------------------------------------
def _address_of(typingctx, buf, o):
    """``_address(buf, o)``: the address of ``buf[o]`` (a 1-D contiguous array) as a typed pointer, for :func:`_carve`."""
    sig = types.CPointer(buf.dtype)(buf, types.intp)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.gep(ary.data, [args[1]])

    return sig, codegen


_address: Any = intrinsic(_address_of)  # typed loosely: the checker sees the typing function's signature


@_inl
def _carve(buf, o, shape):
    """A C-contiguous view of ``shape`` into the buffer ``buf`` (1-D) at offset ``o``, and the offset after it:
    the many small arrays of one cycle come out of a few allocations (an allocation costs ~50 ns). The view is
    made from the address (``numba.carray``), not by slicing and reshaping: a reshape calls numba's C helper
    (~25 ns; the cycle carves ~130 views), and a view without the buffer's reference count costs no reference
    counting when passed to a compiled helper. It must not outlive the call that owns ``buf`` (none is returned)."""
    size = 1
    for k in shape:
        size *= k
    return carray(_address(buf, o), shape), o + size


@_inl
def _tangent_basis(s, E):
    """``surfaces.tangent_basis`` of one unit vector ``s (3,)`` into ``E (3, 2)``."""
    if abs(s[0]) > 0.8:
        r0, r1 = 0.0, 1.0
    else:
        r0, r1 = 1.0, 0.0
    # e1 = s x ref, ref = (r0, r1, 0)
    a0 = -s[2] * r1
    a1 = s[2] * r0
    a2 = s[0] * r1 - s[1] * r0
    nrm = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / nrm, a1 / nrm, a2 / nrm
    E[0, 0], E[1, 0], E[2, 0] = a0, a1, a2
    E[0, 1] = s[1] * a2 - s[2] * a1
    E[1, 1] = s[2] * a0 - s[0] * a2
    E[2, 1] = s[0] * a1 - s[1] * a0


@_jit
def _surface(kind, par, s, c, nrm, dc, dn, need_j, J, S, E):
    """Contact point ``c``, normal ``nrm`` and (with ``need_j``) their tangent-step derivatives ``dc, dn (3, 2)``
    of a built-in surface at ray direction ``s`` (tip coordinates). ``J, S (3, 3)``, ``E (3, 2)`` scratch."""
    _surface_ws(kind, par, s, c, nrm, dc, dn, need_j, J, S, E, np.empty((4, 3, 3)))


@_jit
def _surface_ws(kind, par, s, c, nrm, dc, dn, need_j, J, S, E, ws):
    """:func:`_surface` without allocations, for kernels called at every sample: ``ws (4, 3, 3)`` scratch as well."""
    if kind == SURF_SPHERE:
        r = par[0]
        for k in range(3):
            c[k] = r * s[k]
            nrm[k] = c[k] / r
        if not need_j:
            return
        _tangent_basis(s, E)
        for k in range(3):
            for a in range(2):
                dc[k, a] = r * E[k, a]
        for k in range(3):
            for kk in range(3):
                S[k, kk] = ((1.0 if k == kk else 0.0) - nrm[k] * nrm[kk]) / r
    else:
        g = ws[3, 0]
        y0 = y1 = y2 = ry = g0 = g1 = g2 = gg = hl = rho = 0.0
        if kind == SURF_ELLIPSOID:
            y0, y1, y2 = s[0] / par[0], s[1] / par[1], s[2] / par[2]
            rho = 1.0 / np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
            for k in range(3):
                c[k] = rho * s[k]
            y0, y1, y2 = c[0] / par[0], c[1] / par[1], c[2] / par[2]
            ry = np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
            g[0], g[1], g[2] = y0 / ry / par[0], y1 / ry / par[1], y2 / ry / par[2]
        else:  # capsule
            rad, hl = par[0], par[1]
            sxy = np.hypot(s[0], s[1])
            rho_cyl = rad / max(sxy, 1e-12) if sxy > 1e-12 else np.inf
            sgn = 1.0 if s[2] > 0 else (-1.0 if s[2] < 0 else 0.0)
            sc = s[2] * sgn * hl
            rho_cap = sc + np.sqrt(max(sc * sc - hl * hl + rad * rad, 0.0))
            rho = rho_cyl if abs(rho_cyl * s[2]) <= hl else rho_cap
            for k in range(3):
                c[k] = rho * s[k]
            qz = min(max(c[2], -hl), hl)
            g0, g1, g2 = c[0], c[1], c[2] - qz
            gg = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            g[0], g[1], g[2] = g0 / gg, g1 / gg, g2 / gg
        gn = np.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        for k in range(3):
            nrm[k] = g[k] / gn
        if not need_j:
            return
        # point Jacobian rho (I - s g^T / (g.s)); shape operator P hess P / |g|
        gs = g[0] * s[0] + g[1] * s[1] + g[2] * s[2]
        for k in range(3):
            for kk in range(3):
                J[k, kk] = rho * ((1.0 if k == kk else 0.0) - s[k] * g[kk] / gs)
        Hs = ws[0]
        u = ws[3, 1]
        if kind == SURF_ELLIPSOID:  # hess = (I - ŷŷ^T) / |y| scaled by 1/a_k 1/a_l, y = p / a
            u[0], u[1], u[2] = y0 / ry, y1 / ry, y2 / ry
            for k in range(3):
                for kk in range(3):
                    Hs[k, kk] = ((1.0 if k == kk else 0.0) - u[k] * u[kk]) / ry / par[k] / par[kk]
        else:  # hess = (I - n n^T - [on the cylinder] e_z e_z^T) / |p - axis point|
            u[0], u[1], u[2] = g0 / gg, g1 / gg, g2 / gg
            for k in range(3):
                for kk in range(3):
                    Hs[k, kk] = (1.0 if k == kk else 0.0) - u[k] * u[kk]
            if abs(c[2]) < hl:
                Hs[2, 2] -= 1.0
            for k in range(3):
                for kk in range(3):
                    Hs[k, kk] /= gg
        Pn = ws[1]
        for k in range(3):
            for kk in range(3):
                Pn[k, kk] = (1.0 if k == kk else 0.0) - nrm[k] * nrm[kk]
        T = ws[2]
        for k in range(3):
            for kk in range(3):
                acc = 0.0
                for q in range(3):
                    acc += Pn[k, q] * Hs[q, kk]
                T[k, kk] = acc
        for k in range(3):
            for kk in range(3):
                acc = 0.0
                for q in range(3):
                    acc += T[k, q] * Pn[q, kk]
                S[k, kk] = acc / gn
        _tangent_basis(s, E)
        for k in range(3):
            for a in range(2):
                dc[k, a] = J[k, 0] * E[0, a] + J[k, 1] * E[1, a] + J[k, 2] * E[2, a]
    for k in range(3):
        for a in range(2):
            dn[k, a] = S[k, 0] * dc[0, a] + S[k, 1] * dc[1, a] + S[k, 2] * dc[2, a]


@_jit
def _jacobi_eig(A, lam, Q):
    """Eigen-decomposition of the symmetric ``A (k, k)`` (overwritten) by cyclic Jacobi: ``lam (k,)``, ``Q (k, k)``.

    Converges for any finite input; callers scale ``A`` to entries of order one first.
    """
    k = A.shape[0]
    for i in range(k):
        for j in range(k):
            Q[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(60):
        off = 0.0
        diag = 0.0
        for i in range(k):
            diag += A[i, i] * A[i, i]
            for j in range(i + 1, k):
                off += A[i, j] * A[i, j]
        if off <= 1e-36 * diag or off == 0.0:
            break
        for p in range(k - 1):
            for q in range(p + 1, k):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                cs = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * cs
                for r in range(k):  # A <- A G
                    arp, arq = A[r, p], A[r, q]
                    A[r, p] = cs * arp - sn * arq
                    A[r, q] = sn * arp + cs * arq
                for r in range(k):  # A <- G^T A
                    apr, aqr = A[p, r], A[q, r]
                    A[p, r] = cs * apr - sn * aqr
                    A[q, r] = sn * apr + cs * aqr
                A[p, q] = 0.0
                A[q, p] = 0.0
                for r in range(k):
                    qrp, qrq = Q[r, p], Q[r, q]
                    Q[r, p] = cs * qrp - sn * qrq
                    Q[r, q] = sn * qrp + cs * qrq
    for i in range(k):
        lam[i] = A[i, i]


@_jit
def _pinv_one(H, rtol, out, work, lam, Q):
    """Pseudo-inverse of one symmetric PSD ``H (k, k)`` into ``out``; returns the numerical rank.

    The matrix is scaled by a power of two (exact) to entries of order one, so any finite scale works.
    """
    k = H.shape[0]
    big = 0.0
    for i in range(k):
        for j in range(k):
            big = max(big, abs(H[i, j]))
    if big == 0.0:
        for i in range(k):
            for j in range(k):
                out[i, j] = 0.0
        return 0
    e = math.frexp(big)[1]
    for i in range(k):
        for j in range(k):  # ldexp per entry: 2^-e alone overflows for subnormal input
            work[i, j] = math.ldexp(0.5 * (H[i, j] + H[j, i]), -e)
    _jacobi_eig(work, lam, Q)
    top = lam[0]
    for i in range(1, k):
        top = max(top, lam[i])
    tol = rtol * max(top, _TINY)
    rank = 0
    for i in range(k):
        if lam[i] > tol:
            rank += 1
            lam[i] = 1.0 / lam[i]
        else:
            lam[i] = 0.0
    for i in range(k):
        for j in range(k):
            acc = 0.0
            for q in range(k):
                acc += Q[i, q] * lam[q] * Q[j, q]
            out[i, j] = math.ldexp(acc, -e) if acc != 0.0 else 0.0
    return rank


@_jit
def pinv_sym_kernel(H, rtol):
    """Pseudo-inverses ``(N, k, k)`` and numerical ranks ``(N,)`` of symmetric PSD matrices ``H (N, k, k)``.

    Eigenvalues at or below ``rtol`` times the largest are dropped. ``H`` must be finite (checked by the caller).
    """
    N, k = H.shape[0], H.shape[1]
    out = np.empty((N, k, k))
    rank = np.empty(N, dtype=np.int64)
    work = np.empty((k, k))
    lam = np.empty(k)
    Q = np.empty((k, k))
    for b in range(N):
        rank[b] = _pinv_one(H[b], rtol, out[b], work, lam, Q)
    return out, rank


@_inl
def _chol(A, L, k, shift):
    """Cholesky factor ``L`` (lower) of ``A[:k, :k] + shift I``; False if a pivot is not positive."""
    for j in range(k):
        acc = A[j, j] + shift
        for q in range(j):
            acc -= L[j, q] * L[j, q]
        if not acc > 0.0:
            return False
        L[j, j] = np.sqrt(acc)
        for i in range(j + 1, k):
            acc = A[i, j]
            for q in range(j):
                acc -= L[i, q] * L[j, q]
            L[i, j] = acc / L[j, j]
    return True


@_inl
def _chol_solve(L, b, x, k):
    """``x = (L Lᵀ)⁻¹ b`` of the factor ``L`` (:func:`_chol`; ``b`` and ``x`` may be the same array)."""
    for i in range(k):
        acc = b[i]
        for q in range(i):
            acc -= L[i, q] * x[q]
        x[i] = acc / L[i, i]
    for i in range(k - 1, -1, -1):
        acc = x[i]
        for q in range(i + 1, k):
            acc -= L[q, i] * x[q]
        x[i] = acc / L[i, i]


@_inl
def _chol_inv(L, out, k):
    """``out = (L Lᵀ)⁻¹`` of the factor ``L`` (:func:`_chol`): every unit vector solved, the columns side by side
    (in place: forward ``L⁻¹`` into ``out``, then the backward sweep over it), so that their chains of divisions
    overlap instead of running one after the other (~1.6x faster at 6x6 than one column at a time)."""
    for i in range(k):
        for c in range(k):
            acc = 1.0 if i == c else 0.0
            for q in range(i):
                acc -= L[i, q] * out[q, c]
            out[i, c] = acc / L[i, i]
    for i in range(k - 1, -1, -1):
        for c in range(k):
            acc = out[i, c]
            for q in range(i + 1, k):
                acc -= L[q, i] * out[q, c]
            out[i, c] = acc / L[i, i]


@_jit
def _shifted_inv(H, rtol, out, work, lam, Q):
    """Inverse of ``H + ε I``, ``ε = rtol · trace(H) / k`` (Cholesky; pseudo-inverse if it breaks down)."""
    k = H.shape[0]
    tr = 0.0
    for i in range(k):
        tr += H[i, i]
    eps = rtol * tr / k + _TINY
    if _chol(H, work, k, eps):
        _chol_inv(work, out, k)
        return
    for i in range(k):
        for j in range(k):
            Q[i, j] = H[i, j] + (eps if i == j else 0.0)
    _pinv_one(Q, 0.0, out, work, lam, np.empty((k, k)))


# matrix products on the leading blocks of fixed-size buffers; sizes are run-time arguments so that LLVM
# does not unroll every 6x6x6 product (which made the first compile several times slower)
@_inl
def _mm(A, B, out, r, k, c):
    """``out[:r, :c] = A[:r, :k] @ B[:k, :c]``."""
    for a in range(r):
        for b in range(c):
            acc = 0.0
            for q in range(k):
                acc += A[a, q] * B[q, b]
            out[a, b] = acc


@_inl
def _mtm(A, B, out, r, k, c):
    """``out[:r, :c] = A[:k, :r]^T @ B[:k, :c]``."""
    for a in range(r):
        for b in range(c):
            acc = 0.0
            for q in range(k):
                acc += A[q, a] * B[q, b]
            out[a, b] = acc


@_inl
def _mv(A, x, out, r, k):
    """``out[:r] = A[:r, :k] @ x[:k]``."""
    for a in range(r):
        acc = 0.0
        for q in range(k):
            acc += A[a, q] * x[q]
        out[a] = acc


@_inl
def _mtv(A, x, out, r, k):
    """``out[:r] = A[:k, :r]^T @ x[:k]``."""
    for a in range(r):
        acc = 0.0
        for q in range(k):
            acc += A[q, a] * x[q]
        out[a] = acc


@_inl
def _inv_small(M, Mi, k):
    """Inverse of a 2x2 or 3x3 ``M`` by the adjugate into ``Mi`` (as ``_linalg.inv_small``)."""
    if k == 2:
        det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
        Mi[0, 0], Mi[0, 1] = M[1, 1] / det, -M[0, 1] / det
        Mi[1, 0], Mi[1, 1] = -M[1, 0] / det, M[0, 0] / det
        return
    # columns of the adjugate are cross products of the rows
    for col in range(3):
        r1, r2 = (col + 1) % 3, (col + 2) % 3
        Mi[0, col] = M[r1, 1] * M[r2, 2] - M[r1, 2] * M[r2, 1]
        Mi[1, col] = M[r1, 2] * M[r2, 0] - M[r1, 0] * M[r2, 2]
        Mi[2, col] = M[r1, 0] * M[r2, 1] - M[r1, 1] * M[r2, 0]
    det = M[0, 0] * Mi[0, 0] + M[0, 1] * Mi[1, 0] + M[0, 2] * Mi[2, 0]
    for a in range(3):
        for b in range(3):
            Mi[a, b] /= det


@_inl
def _free_basis(ct, d, nrm, T, Psi):
    """``contact.free_basis`` of one finger into ``Psi (6, 3)`` (first ``k`` columns); the tangent basis into ``T``."""
    for a in range(6):
        for b in range(3):
            Psi[a, b] = 0.0
    if ct == CT_ROLLING_TWIST:
        Psi[0, 1], Psi[0, 2] = -d[2], d[1]
        Psi[1, 0], Psi[1, 2] = d[2], -d[0]
        Psi[2, 0], Psi[2, 1] = -d[1], d[0]
        Psi[3, 0] = Psi[4, 1] = Psi[5, 2] = 1.0
        return
    _tangent_basis(nrm, T)
    for b in range(2):
        t0, t1, t2 = T[0, b], T[1, b], T[2, b]
        if ct == CT_ROLLING:
            Psi[0, b] = d[1] * t2 - d[2] * t1
            Psi[1, b] = d[2] * t0 - d[0] * t2
            Psi[2, b] = d[0] * t1 - d[1] * t0
            Psi[3, b], Psi[4, b], Psi[5, b] = t0, t1, t2
        else:
            Psi[0, b], Psi[1, b], Psi[2, b] = t0, t1, t2


@_inl
def _dpsi_w(ct, d, nrm, T, w, dd, dn, h):
    """``dΨ/dδ_a @ w`` (6,) into ``h`` for the contact's derivatives ``dd, dn (3,)`` (as ``measure._dpsi_w``)."""
    for k in range(6):
        h[k] = 0.0
    if ct == CT_ROLLING_TWIST:
        h[0] = dd[1] * w[2] - dd[2] * w[1]
        h[1] = dd[2] * w[0] - dd[0] * w[2]
        h[2] = dd[0] * w[1] - dd[1] * w[0]
        return
    # a smooth tangent basis through T: T(δ) = (I - n n^T) T  =>  dT = -n (dn^T T)
    tw0 = T[0, 0] * w[0] + T[0, 1] * w[1]
    tw1 = T[1, 0] * w[0] + T[1, 1] * w[1]
    tw2 = T[2, 0] * w[0] + T[2, 1] * w[1]
    dot = dn[0] * tw0 + dn[1] * tw1 + dn[2] * tw2
    e0, e1, e2 = -nrm[0] * dot, -nrm[1] * dot, -nrm[2] * dot
    if ct == CT_ROLLING:
        h[0] = (dd[1] * tw2 - dd[2] * tw1) + (d[1] * e2 - d[2] * e1)
        h[1] = (dd[2] * tw0 - dd[0] * tw2) + (d[2] * e0 - d[0] * e2)
        h[2] = (dd[0] * tw1 - dd[1] * tw0) + (d[0] * e1 - d[1] * e0)
        h[3], h[4], h[5] = e0, e1, e2
    else:
        h[0], h[1], h[2] = e0, e1, e2


@_inl
def _finger(Rm, Wm, Am, zi, mk, ct, k, c, nt, d, nw, T, Psi, B, M, Mi, Bp, P, PA, Hf, gf, tmp):
    """One finger of one sample: world contact ``d``, normal ``nw``, projector ``P`` (masked by ``mk``), the
    least-squares operator ``Bp`` of its whitened free basis, ``PA = P A``, ``Hf = A^T P A``, ``gf = PA^T z``;
    returns ``z^T P z``."""
    _mv(Rm, c, d, 3, 3)
    _mv(Rm, nt, nw, 3, 3)
    _free_basis(ct, d, nw, T, Psi)
    _mm(Wm, Psi, B, 6, 6, k)
    _mtm(B, B, M, k, 6, k)
    _inv_small(M, Mi, k)
    for a in range(k):  # Bp = M^-1 B^T
        for b in range(6):
            acc = 0.0
            for q in range(k):
                acc += Mi[a, q] * B[b, q]
            Bp[a, b] = acc
    for a in range(6):  # P = (I - B Bp) mk
        for b in range(6):
            acc = 1.0 if a == b else 0.0
            for q in range(k):
                acc -= B[a, q] * Bp[q, b]
            P[a, b] = acc * mk
    _mm(P, Am, PA, 6, 6, 6)
    _mtm(Am, PA, Hf, 6, 6, 6)
    _mtv(PA, zi, gf, 6, 6)
    _mv(P, zi, tmp, 6, 6)
    acc = 0.0
    for a in range(6):
        acc += zi[a] * tmp[a]
    return acc


@_inl
def _sample_jacobian(
    Rj, Wj, ctype, dcg, dng, dj, nwj, T, wj, P, PA, Hp, H, g, Vj, ej, JtJg, Jteg, Jj, full_j, Ph, U, t, rV, h, hw, dd, dn, tmp
):
    """Add one sample's Gauss–Newton blocks to ``JtJg (2n, 2n)``, ``Jteg (2n,)`` (and its Jacobian into ``Jj
    (n, 6, 2n)`` with ``full_j``), from the sample's projectors and solved object twist (see ``evaluate_kernel``)."""
    n = Rj.shape[0]
    n2 = 2 * n
    # Kaufman Jacobian: column (i, a) is -(P h - P A t), h = W dΨ_ia w_i, t = H^+ U^T, U = (P A)^T P h
    for i in range(n):
        for a in range(2):
            col = 2 * i + a
            Rm = Rj[i]
            for k in range(3):
                dd[k] = Rm[k, 0] * dcg[i, 0, a] + Rm[k, 1] * dcg[i, 1, a] + Rm[k, 2] * dcg[i, 2, a]
                dn[k] = Rm[k, 0] * dng[i, 0, a] + Rm[k, 1] * dng[i, 1, a] + Rm[k, 2] * dng[i, 2, a]
            _dpsi_w(ctype[i], dj[i], nwj[i], T[i], wj[i], dd, dn, h)
            _mv(Wj[i], h, hw, 6, 6)
            _mv(P[i], hw, Ph[col], 6, 6)
            _mtv(PA[i], Ph[col], U[col], 6, 6)
    for a in range(6):  # t = H^+ U^T
        for c in range(n2):
            acc = 0.0
            for b in range(6):
                acc += Hp[a, b] * U[c, b]
            t[a, c] = acc
    _mv(H, Vj, tmp, 6, 6)
    for a in range(6):
        rV[a] = g[a] - tmp[a]  # zero up to round-off at the solved object twist
    for r in range(n2):  # J^T J = Σ_samples [blockdiag(Ph Ph^T) - U H^+ U^T];  J^T e = Σ_samples [t^T (g - H V) - Ph·e_i]
        for c in range(n2):
            acc = 0.0
            for b in range(6):
                acc += U[r, b] * t[b, c]
            JtJg[r, c] -= acc
    for i in range(n):
        for a in range(2):
            ca = 2 * i + a
            for b in range(2):
                cb = 2 * i + b
                acc = 0.0
                for k in range(6):
                    acc += Ph[ca, k] * Ph[cb, k]
                JtJg[ca, cb] += acc
            acc = 0.0
            for k in range(6):
                acc += t[k, ca] * rV[k] - Ph[ca, k] * ej[i, k]
            Jteg[ca] += acc
    if full_j:
        for i in range(n):
            Ji = Jj[i]
            _mm(PA[i], t, Ji, 6, 6, n2)
            for a in range(2):
                for k in range(6):
                    Ji[k, 2 * i + a] -= Ph[2 * i + a, k]


@_jit
def evaluate_kernel(
    R, A, W, z, mask, ctype, skind, spar, s, c_given, n_given, dc_given, dn_given, need_j, full_j, exact_rank, rank_rtol, shift_rtol
):
    """Compiled :func:`kincontact.measure.evaluate` for ``G`` estimates ``s (G, n, 3)`` over ``m`` samples.

    ``R (m,n,3,3)``, ``A, W (m,n,6,6)``, ``z (m,n,6)``, ``mask (m,n)`` as in ``measure.Problem`` (mask of ones
    when none); ``ctype (n,)`` contact codes, ``skind (n,)``, ``spar (n,3)`` surface codes; ``c_given,
    n_given (G,n,3)``, ``dc_given, dn_given (G,n,3,2)`` the geometry of ``SURF_GIVEN`` fingers (tip
    coordinates). Returns ``(cost, e, V, w, d, nw, c_tip, dc_tip, rank, Hf, gf, cf, JtJ, Jte, J)`` with the
    shapes of :class:`kincontact.measure.Evaluation` (``w (G,m,n,3)`` padded, ``J`` empty unless ``full_j``).
    """
    G, n = s.shape[0], s.shape[1]
    m = R.shape[0]
    n2 = 2 * n
    c_tip = np.empty((G, n, 3))
    n_tip = np.empty((G, n, 3))
    dc_tip = np.zeros((G, n, 3, 2))
    dn_tip = np.zeros((G, n, 3, 2))
    J3 = np.empty((3, 3))
    S3 = np.empty((3, 3))
    E3 = np.empty((3, 2))
    for gi in range(G):
        for i in range(n):
            if skind[i] == SURF_GIVEN:
                for k in range(3):
                    c_tip[gi, i, k] = c_given[gi, i, k]
                    n_tip[gi, i, k] = n_given[gi, i, k]
                    for a in range(2):
                        dc_tip[gi, i, k, a] = dc_given[gi, i, k, a]
                        dn_tip[gi, i, k, a] = dn_given[gi, i, k, a]
            else:
                _surface(skind[i], spar[i], s[gi, i], c_tip[gi, i], n_tip[gi, i], dc_tip[gi, i], dn_tip[gi, i], need_j, J3, S3, E3)

    cost = np.zeros(G)
    e = np.empty((G, m, n, 6))
    V = np.empty((G, m, 6))
    w = np.zeros((G, m, n, 3))
    d = np.empty((G, m, n, 3))
    nw = np.empty((G, m, n, 3))
    rank = np.zeros((G, m), dtype=np.int64)
    Hf = np.empty((G, m, n, 6, 6))
    gf = np.empty((G, m, n, 6))
    cf = np.empty((G, m, n))
    JtJ = np.zeros((G, n2, n2))
    Jte = np.zeros((G, n2))
    J = np.zeros((G, m, n, 6, n2)) if full_j else np.zeros((0, 0, 0, 0, 0))

    # per-sample scratch
    P = np.empty((n, 6, 6))
    PA = np.empty((n, 6, 6))
    Bp = np.zeros((n, 3, 6))
    T = np.zeros((n, 3, 2))
    Psi = np.zeros((6, 3))
    B = np.zeros((6, 3))
    M = np.zeros((3, 3))
    Mi = np.zeros((3, 3))
    H = np.empty((6, 6))
    g = np.empty(6)
    Hp = np.empty((6, 6))
    work = np.empty((6, 6))
    lam = np.empty(6)
    Q = np.empty((6, 6))
    q = np.empty(6)
    tmp = np.empty(6)
    Ph = np.empty((n2, 6))
    U = np.empty((n2, 6))
    t = np.empty((6, n2))
    Jdummy = np.zeros((n, 6, n2))
    rV = np.empty(6)
    h = np.empty(6)
    hw = np.empty(6)
    dd = np.empty(3)
    dn = np.empty(3)
    kf = np.empty(n, dtype=np.int64)
    for i in range(n):
        kf[i] = 3 if ctype[i] == CT_ROLLING_TWIST else 2

    for gi in range(G):
        for j in range(m):
            for a in range(6):
                g[a] = 0.0
                for b in range(6):
                    H[a, b] = 0.0
            for i in range(n):
                cf[gi, j, i] = _finger(R[j, i], W[j, i], A[j, i], z[j, i], mask[j, i], ctype[i], kf[i], c_tip[gi, i], n_tip[gi, i],
                                       d[gi, j, i], nw[gi, j, i], T[i], Psi, B, M, Mi, Bp[i], P[i], PA[i], Hf[gi, j, i], gf[gi, j, i], tmp)
                for a in range(6):
                    g[a] += gf[gi, j, i, a]
                    for b in range(6):
                        H[a, b] += Hf[gi, j, i, a, b]

            # object twist: rank-revealing pseudo-inverse, or the shifted inverse with one refinement step
            Vj = V[gi, j]
            if exact_rank:
                rank[gi, j] = _pinv_one(H, rank_rtol, Hp, work, lam, Q)
                _mv(Hp, g, Vj, 6, 6)
            else:
                _shifted_inv(H, shift_rtol, Hp, work, lam, Q)
                _mv(Hp, g, Vj, 6, 6)
                _mv(H, Vj, tmp, 6, 6)
                for a in range(6):
                    rV[a] = g[a] - tmp[a]
                _mv(Hp, rV, tmp, 6, 6)
                for a in range(6):
                    Vj[a] += tmp[a]
            # residual e = P (z - A V), contact velocities w = Bp (z - A V)
            for i in range(n):
                _mv(A[j, i], Vj, tmp, 6, 6)
                for a in range(6):
                    q[a] = z[j, i, a] - tmp[a]
                ei = e[gi, j, i]
                _mv(P[i], q, ei, 6, 6)
                for a in range(6):
                    cost[gi] += ei[a] * ei[a]
                _mv(Bp[i], q, w[gi, j, i], kf[i], 6)
            if not need_j:
                continue

            Jj = J[gi, j] if full_j else Jdummy
            _sample_jacobian(R[j], W[j], ctype, dc_tip[gi], dn_tip[gi], d[gi, j], nw[gi, j], T, w[gi, j], P, PA, Hp, H, g, V[gi, j],
                             e[gi, j], JtJ[gi], Jte[gi], Jj, full_j, Ph, U, t, rV, h, hw, dd, dn, tmp)
        if need_j:
            JtJg = JtJ[gi]
            for r in range(n2):
                for c in range(r + 1, n2):
                    avg = 0.5 * (JtJg[r, c] + JtJg[c, r])
                    JtJg[r, c] = avg
                    JtJg[c, r] = avg
    return cost, e, V, w, d, nw, c_tip, dc_tip, rank, Hf, gf, cf, JtJ, Jte, J


# building blocks for other compiled modules (kincontact.observer_kernels): public names of the per-sample
# helpers above, so that a kernel elsewhere inlines the same code instead of a copy
surface_kernel = _surface
surface_ws_kernel = _surface_ws  # the same without allocations (kincontact.observer_kernels)
finger_kernel = _finger
sample_jacobian_kernel = _sample_jacobian
shifted_inv_kernel = _shifted_inv
carve_kernel = _carve  # kincontact.observer_kernels, kincontact.hands.compiled: views into their work buffers
chol_kernel = _chol  # kincontact.observer_kernels, kernels_identify: their small factorisations, solves and inverses
chol_inv_kernel = _chol_inv
chol_solve_kernel = _chol_solve  # and kincontact.kernels_identify
pinv_one_kernel = _pinv_one  # kincontact.kernels_identify: the rank-revealing object-twist step
tangent_basis_kernel = _tangent_basis
free_basis_kernel = _free_basis  # kincontact.kernels_identify: the fit statistics and contact velocities
dpsi_w_kernel = _dpsi_w  # kincontact.kernels_identify: the Jacobian columns
