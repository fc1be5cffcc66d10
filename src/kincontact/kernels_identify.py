"""Compiled (numba) normal equations of the batch identification and the landscape: cost, ``JᵀJ``, ``Jᵀe``.

The same numbers as :func:`kincontact.measure.evaluate` (its numpy code is the reference; selected with
``KINCONTACT_KERNELS=numpy``), computed with less work per sample for the two callers that need only the
cost and the Gauss–Newton blocks (:mod:`kincontact.identify`'s solver iterations, :mod:`kincontact.landscape`).
The reference eliminates each finger's contact velocities ``w`` with the projector ``P = I − B (BᵀB)⁻¹ Bᵀ``
(``B = WΨ``, ``Ψ`` the free basis); these kernels use the constraints instead:

* ``Φ ((6−k) × 6)`` spans the twists the contact forbids (``ΦΨ = 0``: ``[I, −[d]×]`` — the relative velocity
  at the contact point — and, for rolling, ``[0, nᵀ]``; for sliding ``[nᵀ, 0]`` and ``[0, I]``). With the twist
  covariance ``C = (WᵀW)⁻¹`` and ``Q = (Φ C Φᵀ)⁻¹``, ``P = W⁻ᵀ Φᵀ Q Φ W⁻¹``, so a finger adds ``Fᵀ Q F`` to the
  object-twist normal matrix and ``Fᵀ Q φ`` to its right-hand side (``F = ΦX``: the object's forbidden motion,
  ``φ = Φt``: the tip's, ``t = W⁻¹z`` the measured twist), and ``ρᵀ Q ρ`` (``ρ = φ − F V``) to the cost — a
  ``(6−k)``-square instead of a 6-square problem, and no subtraction (``H`` is a sum of PSD terms, as accurate
  as its terms; exact fits reach costs at round-off level). A Jacobian column's projected direction needs
  only ``Φ h`` (``h = ∂Ψ/∂δ w``): ``|P h|² = (Φh)ᵀ Q (Φh)``, ``Aᵀ P h = Fᵀ Q Φh``, ``(P h)ᵀ e = (Φh)ᵀ Q ρ``.
* the products that do not depend on the contacts are computed once per problem (:func:`prepare`): the
  measured twists ``t`` and the covariances ``C`` (with a diagonal ``W``, the default weighting and any
  diagonal covariance, only their diagonals ``1/w²``); with a diagonal ``W`` and rolling with twist, the
  common case, a finger's terms are written out in closed form.

The result's post-processing is compiled here too, each against :mod:`kincontact.identify`'s numpy code: the fit
statistics (:func:`fit_stats_kernel`), the contact velocities in the Gauss frames (:func:`contact_velocity_kernel`),
the per-sample rank test (:func:`sample_sv_kernel`), what the information determines with the contacts' covariances
(:func:`determined_kernel`) and the noise estimate of a log without covariance (:func:`hf_noise_kernel`): at
m = 100 the numpy code of these small steps took about 1 ms of a 2.5 ms warm fit, mostly per-call overhead.

``tests/test_identify.py`` checks these kernels against the reference to 1e-9 on all contact types and
surfaces, full and diagonal covariances, with masks. Surfaces the kernels do not evaluate themselves
(``SURF_GIVEN``) go through :func:`kincontact.measure.evaluate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .kernels import (
    CT_ROLLING,
    CT_ROLLING_TWIST,
    SURF_GIVEN,
    chol_inv_kernel,
    chol_kernel,
    chol_solve_kernel,
    dpsi_w_kernel,
    free_basis_kernel,
    pinv_one_kernel,
    scene_codes,
    surface_kernel,
    tangent_basis_kernel,
)

__all__ = [
    "Prepared",
    "prepare",
    "normal_terms_kernel",
    "grid_cost_kernel",
    "retract_kernel",
    "fit_stats_kernel",
    "contact_velocity_kernel",
    "sample_sv_kernel",
    "determined_kernel",
    "hf_noise_kernel",
]

# as kincontact.kernels: one compilation per function, cached on disk, numpy's error model
_jit = njit(cache=True, error_model="numpy")
_inl = njit(cache=True, error_model="numpy", inline="always")


@dataclass(frozen=True)
class Prepared:
    """A problem's contact-independent products in the kernel's layout (float64 / int64, C-contiguous).

    ``R (m,n,3,3)``, ``r (m,n,3)`` (tip origins relative to the centroid), ``mask (m,n)`` (ones when none) as in
    :class:`kincontact.measure.Problem`; ``t = W⁻¹z (m,n,6)`` the measured twists; ``diag``: every ``W`` is
    diagonal, then ``cd (m,n,6)`` the diagonals of the covariances ``C = (WᵀW)⁻¹`` (and ``Cf`` a ``(1,1,6,6)``
    placeholder), otherwise ``Cf (m,n,6,6)`` the covariances, ``Wi (m,n,6,6)`` the inverse whitenings ``W⁻¹`` (for
    the fit statistics) and ``Wf`` the whitenings (``cd`` a ``(1,1,6)`` placeholder; ``Wi``, ``Wf`` ``(1,1,6,6)``
    placeholders with a diagonal ``W``); the scene's codes; ``given``: whether a surface needs
    :func:`kincontact.measure.evaluate` (``SURF_GIVEN``).
    """

    R: np.ndarray
    r: np.ndarray
    t: np.ndarray
    cd: np.ndarray
    Cf: np.ndarray
    mask: np.ndarray
    ctype: np.ndarray
    skind: np.ndarray
    spar: np.ndarray
    given: bool
    diag: bool
    Wi: np.ndarray
    Wf: np.ndarray

    def args(self) -> tuple:
        """The arrays :func:`normal_terms_kernel` and :func:`grid_cost_kernel` take first, in their order."""
        return (self.R, self.r, self.t, self.cd, self.Cf, self.mask, self.ctype, self.skind, self.spar, self.diag)


def prepare(problem) -> Prepared:
    """The :class:`Prepared` products of a :class:`kincontact.measure.Problem` (computed once per problem)."""
    f = np.ascontiguousarray
    m, n = problem.m, problem.n
    # a writable copy: the view of a mask already (m, n) float64 is read-only, a second argument type that
    # numba would compile the kernels for once more
    mask = np.ones((m, n)) if problem.mask is None else np.array(np.broadcast_to(problem.mask, (m, n)), dtype=float)
    W = f(problem.W, dtype=float)
    t, cd, Cf, Wi, diag = _products_kernel(W, f(problem.z, dtype=float))
    ct, kind, par, todo, _ = scene_codes(tuple(problem.scene.surfaces), tuple(problem.scene.contact_types))
    return Prepared(f(problem.R, dtype=float), f(problem.r, dtype=float), t, cd, Cf, mask, ct, kind, par, bool(len(todo)), diag, Wi,
                    np.zeros((1, 1, 6, 6)) if diag else W)


@_jit
def _products_kernel(W, z):
    """``(t = W⁻¹z, diag(C), C = (WᵀW)⁻¹, W⁻¹, every W exactly diagonal)`` (:class:`Prepared`); ``W⁻¹`` by Gaussian
    elimination with partial pivoting, ``C = W⁻¹ W⁻ᵀ`` (no normal matrix is formed)."""
    m, n = W.shape[0], W.shape[1]
    diag = True
    for j in range(m):
        for i in range(n):
            for a in range(6):
                for q in range(6):
                    if q != a and W[j, i, a, q] != 0.0:
                        diag = False
    t = np.empty((m, n, 6))
    if diag:
        cd = np.empty((m, n, 6))
        for j in range(m):
            for i in range(n):
                for a in range(6):
                    wa = W[j, i, a, a]
                    t[j, i, a] = z[j, i, a] / wa
                    cd[j, i, a] = 1.0 / (wa * wa)
        return t, cd, np.zeros((1, 1, 6, 6)), np.zeros((1, 1, 6, 6)), diag
    Cf = np.empty((m, n, 6, 6))
    Wi = np.empty((m, n, 6, 6))
    Aw = np.empty((6, 12))
    for j in range(m):
        for i in range(n):
            for a in range(6):  # [W | I] -> [I | W^-1]
                for c in range(6):
                    Aw[a, c] = W[j, i, a, c]
                    Aw[a, 6 + c] = 1.0 if a == c else 0.0
            for c in range(6):
                p = c
                for a in range(c + 1, 6):
                    if abs(Aw[a, c]) > abs(Aw[p, c]):
                        p = a
                if p != c:
                    for q in range(12):
                        Aw[c, q], Aw[p, q] = Aw[p, q], Aw[c, q]
                piv = Aw[c, c]
                for q in range(12):
                    Aw[c, q] /= piv
                for a in range(6):
                    if a != c:
                        fa = Aw[a, c]
                        if fa != 0.0:
                            for q in range(12):
                                Aw[a, q] -= fa * Aw[c, q]
            for a in range(6):
                acc = 0.0
                for q in range(6):
                    acc += Aw[a, 6 + q] * z[j, i, q]
                t[j, i, a] = acc
                for c in range(6):
                    Wi[j, i, a, c] = Aw[a, 6 + c]
                    acc = 0.0
                    for q in range(6):
                        acc += Aw[a, 6 + q] * Aw[c, 6 + q]
                    Cf[j, i, a, c] = acc
    return t, np.zeros((1, 1, 6)), Cf, Wi, diag


@_jit
def retract_kernel(s, delta):
    """:func:`kincontact.measure.retract` of unit directions ``s (n, 3)`` by tangent steps ``delta (2n,)``."""
    n = s.shape[0]
    out = np.empty((n, 3))
    T = np.empty((3, 2))
    for i in range(n):
        tangent_basis_kernel(s[i], T)
        acc = 0.0
        for k in range(3):
            out[i, k] = s[i, k] + (T[k, 0] * delta[2 * i] + T[k, 1] * delta[2 * i + 1])  # measure.retract's order
            acc += out[i, k] * out[i, k]
        nr = np.sqrt(acc)
        for k in range(3):
            out[i, k] /= nr
    return out


@_inl
def _n_free(ct):
    """Free components of a contact type (``ContactType.n_free``)."""
    return 3 if ct == CT_ROLLING_TWIST else 2


@_inl
def _spd_inv(S, Q, nc, L):
    """Inverse of the symmetric positive definite ``S (nc, nc)`` into ``Q``: the adjugate for ``nc = 3``, otherwise
    (``nc = 4``) by Cholesky (``L`` scratch)."""
    if nc == 3:
        Q[0, 0] = S[1, 1] * S[2, 2] - S[1, 2] * S[1, 2]
        Q[0, 1] = S[0, 2] * S[1, 2] - S[0, 1] * S[2, 2]
        Q[0, 2] = S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]
        Q[1, 1] = S[0, 0] * S[2, 2] - S[0, 2] * S[0, 2]
        Q[1, 2] = S[0, 2] * S[0, 1] - S[0, 0] * S[1, 2]
        Q[2, 2] = S[0, 0] * S[1, 1] - S[0, 1] * S[0, 1]
        det = S[0, 0] * Q[0, 0] + S[0, 1] * Q[0, 1] + S[0, 2] * Q[0, 2]
        for a in range(3):
            for c in range(a, 3):
                Q[a, c] /= det
                Q[c, a] = Q[a, c]
        return
    for c in range(nc):
        acc = S[c, c]
        for q in range(c):
            acc -= L[c, q] * L[c, q]
        L[c, c] = np.sqrt(acc)
        for a in range(c + 1, nc):
            acc = S[a, c]
            for q in range(c):
                acc -= L[a, q] * L[c, q]
            L[a, c] = acc / L[c, c]
    for c in range(nc):  # columns of L^-1 (lower) into Q's lower triangle ...
        for a in range(nc):
            if a < c:
                Q[a, c] = 0.0
                continue
            acc = 1.0 if a == c else 0.0
            for q in range(c, a):
                acc -= L[a, q] * Q[q, c]
            Q[a, c] = acc / L[a, a]
    for a in range(nc):  # ... then Q = L^-T L^-1 (symmetric), overwriting from the top left
        for c in range(a, nc):
            acc = 0.0
            for q in range(c, nc):
                acc += Q[q, a] * Q[q, c]
            L[a, c] = acc
    for a in range(nc):
        for c in range(a, nc):
            Q[a, c] = L[a, c]
            Q[c, a] = L[a, c]


@_jit
def _constraints(ct, d, nw, cdi, Ci, ri, diag, T, Phi, Q, F, S, L):
    """The forbidden twists of one contact (module docstring): ``Phi (nc, 6)`` at the world contact ``d`` and normal
    ``nw`` (and, for rolling/sliding, ``nw``'s tangent basis ``T``), ``Q = (Φ C Φᵀ)⁻¹`` (``C``: ``diag(cdi)`` or ``Ci``)
    and ``F = Φ X`` (``X`` the change of reference point to the centroid, tip offset ``ri``); returns ``nc``."""
    d0, d1, d2 = d[0], d[1], d[2]
    nc = 3
    for a in range(4):
        for c in range(6):
            Phi[a, c] = 0.0
    if ct == CT_ROLLING_TWIST or ct == CT_ROLLING:  # [I, -[d]x] (velocity at the contact point) ...
        for a in range(3):
            Phi[a, a] = 1.0
        Phi[0, 4], Phi[0, 5], Phi[1, 3], Phi[1, 5], Phi[2, 3], Phi[2, 4] = d2, -d1, -d2, d0, d1, -d0
        if ct == CT_ROLLING:  # ... and no spin about the normal
            tangent_basis_kernel(nw, T)
            Phi[3, 3], Phi[3, 4], Phi[3, 5] = nw[0], nw[1], nw[2]
            nc = 4
    else:  # sliding: no normal velocity, no rotation
        tangent_basis_kernel(nw, T)
        Phi[0, 0], Phi[0, 1], Phi[0, 2] = nw[0], nw[1], nw[2]
        Phi[1, 3] = Phi[2, 4] = Phi[3, 5] = 1.0
        nc = 4
    for a in range(nc):  # S = Phi C Phi^T
        for c in range(a, nc):
            acc = 0.0
            if diag:
                for q in range(6):
                    acc += Phi[a, q] * cdi[q] * Phi[c, q]
            else:
                for q in range(6):
                    acc2 = 0.0
                    for r in range(6):
                        acc2 += Ci[q, r] * Phi[c, r]
                    acc += Phi[a, q] * acc2
            S[a, c] = acc
            S[c, a] = acc
    _spd_inv(S, Q, nc, L)
    for a in range(nc):  # F = Phi X: (u, w) -> (u, w - u x r)
        u0, u1, u2 = Phi[a, 0], Phi[a, 1], Phi[a, 2]
        F[a, 0], F[a, 1], F[a, 2] = u0, u1, u2
        F[a, 3] = Phi[a, 3] - (u1 * ri[2] - u2 * ri[1])
        F[a, 4] = Phi[a, 4] - (u2 * ri[0] - u0 * ri[2])
        F[a, 5] = Phi[a, 5] - (u0 * ri[1] - u1 * ri[0])
    return nc


@_inl
def _rt_diag_constraints(d, cdi, ri, Phi, Q, F):
    """:func:`_constraints` in closed form for rolling with twist and a diagonal ``W``: ``Φ = [I, −[d]×]``,
    ``S = C_v + [d]× C_ω [d]×ᵀ`` (its adjugate), ``F = [I, −[p]×]`` (``p = r + d``: the contact point relative to the
    centroid); returns 3."""
    d0, d1, d2 = d[0], d[1], d[2]
    c0, c1, c2, c3, c4, c5 = cdi[0], cdi[1], cdi[2], cdi[3], cdi[4], cdi[5]
    s00 = c0 + c4 * d2 * d2 + c5 * d1 * d1
    s11 = c1 + c3 * d2 * d2 + c5 * d0 * d0
    s22 = c2 + c3 * d1 * d1 + c4 * d0 * d0
    s01 = -c5 * d0 * d1
    s02 = -c4 * d0 * d2
    s12 = -c3 * d1 * d2
    i00 = s11 * s22 - s12 * s12
    i01 = s02 * s12 - s01 * s22
    i02 = s01 * s12 - s02 * s11
    i11 = s00 * s22 - s02 * s02
    i12 = s02 * s01 - s00 * s12
    i22 = s00 * s11 - s01 * s01
    det = s00 * i00 + s01 * i01 + s02 * i02
    q00, q01, q02, q11, q12, q22 = i00 / det, i01 / det, i02 / det, i11 / det, i12 / det, i22 / det
    Q[0, 0], Q[0, 1], Q[0, 2], Q[1, 1], Q[1, 2], Q[2, 2] = q00, q01, q02, q11, q12, q22
    Q[1, 0], Q[2, 0], Q[2, 1] = q01, q02, q12
    p0, p1, p2 = ri[0] + d0, ri[1] + d1, ri[2] + d2
    for a in range(3):
        for c in range(6):
            Phi[a, c] = 0.0
            F[a, c] = 0.0
        Phi[a, a] = F[a, a] = 1.0
    Phi[0, 4], Phi[0, 5], Phi[1, 3], Phi[1, 5], Phi[2, 3], Phi[2, 4] = d2, -d1, -d2, d0, d1, -d0
    F[0, 4], F[0, 5], F[1, 3], F[1, 5], F[2, 3], F[2, 4] = p2, -p1, -p2, p0, p1, -p0
    return 3


@_inl
def _constraint_terms(ct, d, nw, cdi, Ci, ri, diag, T, Phi, Q, F, S, L):
    """:func:`_constraints`, in closed form (inlined) for the common case, rolling with twist and a diagonal ``W``;
    otherwise by the general function (compiled once, called: less code in every kernel that uses it)."""
    if ct == CT_ROLLING_TWIST and diag:
        return _rt_diag_constraints(d, cdi, ri, Phi, Q, F)
    return _constraints(ct, d, nw, cdi, Ci, ri, diag, T, Phi, Q, F, S, L)


@_inl
def _finger(ct, Rm, ci, ni, cdi, Ci, ti, ri, mk, diag, d, nw, T, Phi, Q, F, phi, S, L, H, g):
    """One finger of one sample in the constraint form (module docstring): world contact ``d`` and normal ``nw``
    from the tip's ``ci``, ``ni``; the constraints ``Phi (nc, 6)`` (and, for rolling/sliding, the tangent basis ``T``
    of ``nw``), ``Q = (Φ C Φᵀ)⁻¹``, ``F = Φ X``, ``phi = Φ t``; adds ``mk FᵀQF`` to ``H``'s upper triangle and
    ``mk FᵀQφ`` to ``g``. Returns ``nc = 6 − k``. ``S``, ``L`` scratch."""
    for a in range(3):
        d[a] = Rm[a, 0] * ci[0] + Rm[a, 1] * ci[1] + Rm[a, 2] * ci[2]
        nw[a] = Rm[a, 0] * ni[0] + Rm[a, 1] * ni[1] + Rm[a, 2] * ni[2]
    nc = _constraint_terms(ct, d, nw, cdi, Ci, ri, diag, T, Phi, Q, F, S, L)
    if ct == CT_ROLLING_TWIST and diag:  # closed form (_rt_diag_constraints): F = [I, -[p]x]
        d0, d1, d2 = d[0], d[1], d[2]
        q00, q01, q02, q11, q12, q22 = Q[0, 0], Q[0, 1], Q[0, 2], Q[1, 1], Q[1, 2], Q[2, 2]
        p0, p1, p2 = F[1, 5], F[2, 3], F[0, 4]
        t0, t1, t2, t3, t4, t5 = ti[0], ti[1], ti[2], ti[3], ti[4], ti[5]
        f0 = t0 + t4 * d2 - t5 * d1  # the tip's velocity at the contact point
        f1 = t1 + t5 * d0 - t3 * d2
        f2 = t2 + t3 * d1 - t4 * d0
        phi[0], phi[1], phi[2] = f0, f1, f2
        # H += mk [Q, -Q[p]x; [p]x^T... ]: with B = Q [p]x, H_vv += Q, H_vw -= B, H_ww -= [p]x B
        b00 = q01 * p2 - q02 * p1
        b01 = q02 * p0 - q00 * p2
        b02 = q00 * p1 - q01 * p0
        b10 = q11 * p2 - q12 * p1
        b11 = q12 * p0 - q01 * p2
        b12 = q01 * p1 - q11 * p0
        b20 = q12 * p2 - q22 * p1
        b21 = q22 * p0 - q02 * p2
        b22 = q02 * p1 - q12 * p0
        H[0, 0] += mk * q00
        H[0, 1] += mk * q01
        H[0, 2] += mk * q02
        H[1, 1] += mk * q11
        H[1, 2] += mk * q12
        H[2, 2] += mk * q22
        H[0, 3] -= mk * b00
        H[0, 4] -= mk * b01
        H[0, 5] -= mk * b02
        H[1, 3] -= mk * b10
        H[1, 4] -= mk * b11
        H[1, 5] -= mk * b12
        H[2, 3] -= mk * b20
        H[2, 4] -= mk * b21
        H[2, 5] -= mk * b22
        H[3, 3] += mk * (p2 * b10 - p1 * b20)
        H[3, 4] += mk * (p2 * b11 - p1 * b21)
        H[3, 5] += mk * (p2 * b12 - p1 * b22)
        H[4, 4] += mk * (p0 * b21 - p2 * b01)
        H[4, 5] += mk * (p0 * b22 - p2 * b02)
        H[5, 5] += mk * (p1 * b02 - p0 * b12)
        l0 = q00 * f0 + q01 * f1 + q02 * f2
        l1 = q01 * f0 + q11 * f1 + q12 * f2
        l2 = q02 * f0 + q12 * f1 + q22 * f2
        g[0] += mk * l0
        g[1] += mk * l1
        g[2] += mk * l2
        g[3] += mk * (p1 * l2 - p2 * l1)
        g[4] += mk * (p2 * l0 - p0 * l2)
        g[5] += mk * (p0 * l1 - p1 * l0)
        return 3
    for a in range(nc):  # phi = Phi t
        acc = 0.0
        for q in range(6):
            acc += Phi[a, q] * ti[q]
        phi[a] = acc
    for a in range(nc):  # S <- Q F (nc x 6), reusing the scratch
        for c in range(6):
            acc = 0.0
            for q in range(nc):
                acc += Q[a, q] * F[q, c]
            L[a, c] = acc
    for a in range(6):
        for c in range(a, 6):
            acc = 0.0
            for q in range(nc):
                acc += F[q, a] * L[q, c]
            H[a, c] += mk * acc
        acc = 0.0
        for q in range(nc):
            acc += L[q, a] * phi[q]
        g[a] += mk * acc
    return nc


@_inl
def _residual(nc, Q, F, phi, V, rho, lam):
    """The finger's constraint residual ``rho = φ − F V``, ``lam = Q rho``; returns ``rhoᵀ Q rho`` (unmasked)."""
    for a in range(nc):
        acc = phi[a]
        for q in range(6):
            acc -= F[a, q] * V[q]
        rho[a] = acc
    out = 0.0
    for a in range(nc):
        acc = 0.0
        for q in range(nc):
            acc += Q[a, q] * rho[q]
        lam[a] = acc
        out += rho[a] * acc
    return out


@_inl
def _fitted_w(ct, nc, Phi, lam, cdi, Ci, ti, ri, V, diag, T, u, v, w):
    """The finger's fitted contact velocities ``w (k,)`` (components in ``contact.free_basis``'s basis): the least-squares
    fit in the ``W`` metric is ``Ψw = t' − C Φᵀ λ`` (``t' = t − X V``), read off ``Ψ``'s identity (rolling with twist)
    or tangent rows. ``u``, ``v (6,)`` scratch."""
    for q in range(6):
        acc = 0.0
        for a in range(nc):
            acc += Phi[a, q] * lam[a]
        v[q] = acc
    for q in range(6):
        if diag:
            u[q] = cdi[q] * v[q]
        else:
            acc = 0.0
            for r in range(6):
                acc += Ci[q, r] * v[r]
            u[q] = acc
    # Psi w = t - X V - u, X V = (V_v - r x V_w, V_w)
    v[0] = ti[0] - V[0] + (ri[1] * V[5] - ri[2] * V[4]) - u[0]
    v[1] = ti[1] - V[1] + (ri[2] * V[3] - ri[0] * V[5]) - u[1]
    v[2] = ti[2] - V[2] + (ri[0] * V[4] - ri[1] * V[3]) - u[2]
    for q in range(3, 6):
        v[q] = ti[q] - V[q] - u[q]
    if ct == CT_ROLLING_TWIST:
        w[0], w[1], w[2] = v[3], v[4], v[5]
        return
    o = 3 if ct == CT_ROLLING else 0
    for b in range(2):
        w[b] = T[0, b] * v[o] + T[1, b] * v[o + 1] + T[2, b] * v[o + 2]
    w[2] = 0.0


@_inl
def _solve_twist(H, g, shift_rtol, L, V, rV, tmp):
    """Symmetrise ``H`` (upper triangle given) and solve the object twist ``V = (H + εI)⁻¹ g`` with one refinement
    step, as kincontact.measure (``ε = shift_rtol`` · mean eigenvalue); ``L`` its Cholesky factor."""
    tr = 0.0
    for a in range(6):
        tr += H[a, a]
        for c in range(a):
            H[a, c] = H[c, a]
    _chol_shifted(H, shift_rtol * tr / 6.0 + 1e-300, L)
    chol_solve_kernel(L, g, V, 6)
    for a in range(6):
        acc = g[a]
        for q in range(6):
            acc -= H[a, q] * V[q]
        rV[a] = acc
    chol_solve_kernel(L, rV, tmp, 6)
    for a in range(6):
        V[a] += tmp[a]


@_inl
def _chol_shifted(H, eps, L):
    """Cholesky factor ``L`` of ``H + eps I`` (6x6, lower); the shift grows tenfold until it succeeds (a matrix
    that is PSD only up to round-off)."""
    for _attempt in range(40):
        if chol_kernel(H, L, 6, eps):
            return
        eps = 10.0 * eps + 1e-300


@_inl
def _pinv_fast(H, rank_rtol, Hp, L, work, lam, Q):
    """``kernels``' rank-revealing pseudo-inverse of the symmetric PSD 6x6 ``H`` into ``Hp``, returns the rank; by
    Cholesky when that proves full rank (``1/|H⁻¹|_F ≤ λ_min`` above ``rank_rtol · trace(H) ≥ rank_rtol · λ_max``:
    then ``H⁺ = H⁻¹``), by the eigendecomposition otherwise."""
    tr = 0.0
    for a in range(6):
        tr += H[a, a]
    if tr > 0.0 and chol_kernel(H, L, 6, 0.0):
        chol_inv_kernel(L, Hp, 6)
        fro = 0.0
        for c in range(6):
            for a in range(6):
                fro += Hp[a, c] * Hp[a, c]
        if 1.0 / np.sqrt(fro) > rank_rtol * tr:
            return 6
    return pinv_one_kernel(H, rank_rtol, Hp, work, lam, Q)


@_inl
def _chol_forward(L, b, x):
    """``x = L⁻¹ b`` (6,), ``L`` lower triangular."""
    for i in range(6):
        acc = b[i]
        for q in range(i):
            acc -= L[i, q] * x[q]
        x[i] = acc / L[i, i]


@_jit
def normal_terms_kernel(R, rr, tw, cd, Cf, mask, ctype, skind, spar, diag, s, need_j, shift_rtol, exact, rank_rtol):
    """Cost ``(G,)`` and (with ``need_j``) ``JᵀJ (G, 2n, 2n)``, ``Jᵀe (G, 2n)`` at ray directions ``s (G, n, 3)``:
    :func:`kincontact.measure.evaluate`'s ``cost``, ``JtJ``, ``Jte`` (built-in surfaces only; arrays of :class:`Prepared`),
    in the constraint form (module docstring). Where the object-twist step is rank-deficient (fewer fingers than it
    needs) the derivatives depend on the shift's round-off, as the reference's do; the cost does not.

    With ``exact`` the object-twist step is ``evaluate(exact_rank=True)``'s (rank-revealing pseudo-inverse, eigenvalues
    below ``rank_rtol`` of the largest dropped: minimum-norm object twist, derivatives free of the shift) and the
    per-sample results are returned too: ``(cost, JᵀJ, Jᵀe, V (G,m,6), w (G,m,n,3), d, nw (G,m,n,3), rank (G,m),
    H⁺ (G,m,6,6), c_tip (G,n,3), dc_tip (G,n,3,2))`` (``dc_tip`` also without ``need_j``); otherwise those arrays are
    placeholders."""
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
    Phi = np.zeros((n, 4, 6))
    Q = np.zeros((n, 4, 4))
    F = np.zeros((n, 4, 6))
    phi = np.zeros((n, 4))
    lam = np.zeros((n, 4))
    T = np.zeros((n, 3, 2))
    ncf = np.empty(n, dtype=np.int64)
    Sc = np.empty((4, 6))
    Lc = np.empty((4, 6))
    rho = np.empty(4)
    H = np.empty((6, 6))
    g = np.empty(6)
    L = np.zeros((6, 6))
    colv = np.empty(6)
    V = np.empty(6)
    rV = np.empty(6)
    tmp = np.empty(6)
    u6 = np.empty(6)
    v6 = np.empty(6)
    d = np.empty((n, 3))
    nw = np.empty((n, 3))
    w = np.zeros((n, 3))
    dd = np.empty(3)
    dn = np.empty(3)
    h = np.empty(6)
    psi = np.zeros((n2, 4))
    mu = np.zeros((n2, 4))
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
    lamE = np.empty(6)
    Qe = np.empty((6, 6))
    for gi in range(G):
        for i in range(n):
            surface_kernel(skind[i], spar[i], s[gi, i], c_tip[i], n_tip[i], dc_tip[i], dn_tip[i], need_j or exact, J3, S3, E3)
            for a in range(3):
                ctip_out[gi, i, a] = c_tip[i, a]
                for c in range(2):
                    dctip_out[gi, i, a, c] = dc_tip[i, a, c]
        for j in range(m):
            for a in range(6):
                g[a] = 0.0
                for c in range(6):
                    H[a, c] = 0.0
            for i in range(n):
                jd, idg = (j, i) if diag else (0, 0)
                jf, idf = (0, 0) if diag else (j, i)
                ncf[i] = _finger(ctype[i], R[j, i], c_tip[i], n_tip[i], cd[jd, idg], Cf[jf, idf], tw[j, i], rr[j, i], mask[j, i], diag,
                                 d[i], nw[i], T[i], Phi[i], Q[i], F[i], phi[i], Sc, Lc, H, g)
            if exact:  # rank-revealing: minimum-norm object twist (as measure.evaluate(exact_rank=True))
                for a in range(6):
                    for c in range(a):
                        H[a, c] = H[c, a]
                rank_out[gi, j] = _pinv_fast(H, rank_rtol, Hp, L, work, lamE, Qe)
                for a in range(6):
                    acc = 0.0
                    for q in range(6):
                        acc += Hp[a, q] * g[q]
                    V[a] = acc
                    V_out[gi, j, a] = acc
                    for c in range(6):
                        Hp_out[gi, j, a, c] = Hp[a, c]
            else:
                _solve_twist(H, g, shift_rtol, L, V, rV, tmp)
            for i in range(n):
                cost[gi] += mask[j, i] * _residual(ncf[i], Q[i], F[i], phi[i], V, rho, lam[i])
                if need_j or exact:
                    jd, idg = (j, i) if diag else (0, 0)
                    jf, idf = (0, 0) if diag else (j, i)
                    _fitted_w(ctype[i], ncf[i], Phi[i], lam[i], cd[jd, idg], Cf[jf, idf], tw[j, i], rr[j, i], V, diag, T[i], u6, v6, w[i])
                if exact:
                    for a in range(3):
                        w_out[gi, j, i, a] = w[i, a]
                        d_out[gi, j, i, a] = d[i, a]
                        nw_out[gi, j, i, a] = nw[i, a]
            if not need_j:
                continue
            # Kaufman Jacobian: column (i, a) is -(P h - P A t), h = dPsi_ia w_i; with psi = Phi h and mu = Q psi:
            # |P h|^2 terms psi^T mu, U = A^T P h = mk F^T mu, (P h)^T e = mk psi^T lam; t = (H + eps I)^-1 U^T, or H^+ U^T
            for i in range(n):
                nc = ncf[i]
                Rm = R[j, i]
                mk = mask[j, i]
                rt = ctype[i] == CT_ROLLING_TWIST
                for a in range(2):
                    col = 2 * i + a
                    for q in range(3):
                        dd[q] = Rm[q, 0] * dc_tip[i, 0, a] + Rm[q, 1] * dc_tip[i, 1, a] + Rm[q, 2] * dc_tip[i, 2, a]
                    if rt:  # h = (dd x w, 0), Phi h = dd x w; F = [I, -[p]x], F^T mu = (mu, p x mu)
                        wi = w[i]
                        psi[col, 0] = dd[1] * wi[2] - dd[2] * wi[1]
                        psi[col, 1] = dd[2] * wi[0] - dd[0] * wi[2]
                        psi[col, 2] = dd[0] * wi[1] - dd[1] * wi[0]
                    else:
                        for q in range(3):
                            dn[q] = Rm[q, 0] * dn_tip[i, 0, a] + Rm[q, 1] * dn_tip[i, 1, a] + Rm[q, 2] * dn_tip[i, 2, a]
                        dpsi_w_kernel(ctype[i], d[i], nw[i], T[i], w[i], dd, dn, h)
                        for q in range(nc):
                            acc = 0.0
                            for c in range(6):
                                acc += Phi[i, q, c] * h[c]
                            psi[col, q] = acc
                    for q in range(nc):
                        acc = 0.0
                        for r in range(nc):
                            acc += Q[i, q, r] * psi[col, r]
                        mu[col, q] = acc
                    if rt:
                        m0, m1, m2 = mu[col, 0], mu[col, 1], mu[col, 2]
                        p0, p1, p2 = rr[j, i, 0] + d[i, 0], rr[j, i, 1] + d[i, 1], rr[j, i, 2] + d[i, 2]
                        U[col, 0], U[col, 1], U[col, 2] = mk * m0, mk * m1, mk * m2
                        U[col, 3] = mk * (p1 * m2 - p2 * m1)
                        U[col, 4] = mk * (p2 * m0 - p0 * m2)
                        U[col, 5] = mk * (p0 * m1 - p1 * m0)
                    else:
                        for c in range(6):
                            acc = 0.0
                            for q in range(nc):
                                acc += F[i, q, c] * mu[col, q]
                            U[col, c] = mk * acc
            for a in range(6):
                acc = g[a]
                for q in range(6):
                    acc -= H[a, q] * V[q]
                rV[a] = acc
            # U (H + eps I)^-1 U^T = Y^T Y with Y = L^-1 U^T (forward substitution only), t^T rV = Y^T (L^-1 rV);
            # exact: t = H^+ U^T
            if exact:
                for c in range(n2):
                    for a in range(6):
                        acc = 0.0
                        for q in range(6):
                            acc += Hp[a, q] * U[c, q]
                        t[a, c] = acc
                for a in range(6):
                    tmp[a] = rV[a]
            else:
                for c in range(n2):
                    _chol_forward(L, U[c], colv)
                    for a in range(6):
                        t[a, c] = colv[a]
                _chol_forward(L, rV, tmp)
            JtJg, Jteg = JtJ[gi], Jte[gi]
            for r in range(n2):
                for c in range(r, n2):
                    acc = 0.0
                    for q in range(6):
                        acc += (U[r, q] if exact else t[q, r]) * t[q, c]
                    JtJg[r, c] -= acc
            for i in range(n):
                nc = ncf[i]
                mk = mask[j, i]
                for a in range(2):
                    ca = 2 * i + a
                    for c in range(a, 2):
                        cb = 2 * i + c
                        acc = 0.0
                        for q in range(nc):
                            acc += psi[ca, q] * mu[cb, q]
                        JtJg[ca, cb] += mk * acc
                    acc = 0.0
                    for q in range(6):
                        acc += t[q, ca] * tmp[q]
                    acc2 = 0.0
                    for q in range(nc):
                        acc2 += psi[ca, q] * lam[i, q]
                    Jteg[ca] += acc - mk * acc2
        if need_j:
            JtJg = JtJ[gi]
            for r in range(n2):
                for c in range(r):
                    JtJg[r, c] = JtJg[c, r]
    return cost, JtJ, Jte, V_out, w_out, d_out, nw_out, rank_out, Hp_out, ctip_out, dctip_out


@_jit
def grid_cost_kernel(R, rr, tw, cd, Cf, mask, ctype, skind, spar, diag, atom_s, atom_finger, point_atoms, shift_rtol):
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
    need_j = NA < 0  # False, as a run-time value: a literal would compile another specialisation of the surface kernel
    for a in range(NA):
        f = atom_finger[a]
        surface_kernel(skind[f], spar[f], atom_s[a], c_at[a], n_at[a], dc, dnn, need_j, J3, S3, E3)
    Phi = np.zeros((4, 6))
    Q_at = np.zeros((NA, 4, 4))
    F_at = np.zeros((NA, 4, 6))
    phi_at = np.zeros((NA, 4))
    nc_at = np.zeros(NA, dtype=np.int64)
    dH = np.zeros((NA, 6, 6))
    dg = np.zeros((NA, 6))
    d = np.empty(3)
    nw = np.empty(3)
    T = np.zeros((3, 2))
    Sc = np.empty((4, 6))
    Lc = np.empty((4, 6))
    rho = np.empty(4)
    lam = np.empty(4)
    H = np.empty((6, 6))
    g = np.empty(6)
    L = np.zeros((6, 6))
    V = np.empty(6)
    rV = np.empty(6)
    tmp = np.empty(6)
    cost = np.zeros(P)
    for j in range(m):
        for a in range(NA):
            f = atom_finger[a]
            for q in range(6):
                dg[a, q] = 0.0
                for c in range(6):
                    dH[a, q, c] = 0.0
            jd, fd = (j, f) if diag else (0, 0)
            jf, ff = (0, 0) if diag else (j, f)
            nc_at[a] = _finger(ctype[f], R[j, f], c_at[a], n_at[a], cd[jd, fd], Cf[jf, ff], tw[j, f], rr[j, f], mask[j, f], diag,
                               d, nw, T, Phi, Q_at[a], F_at[a], phi_at[a], Sc, Lc, dH[a], dg[a])
        for pt in range(P):
            for q in range(6):
                g[q] = 0.0
                for c in range(q, 6):
                    H[q, c] = 0.0
            for i in range(n):
                a = point_atoms[pt, i]
                for q in range(6):
                    g[q] += dg[a, q]
                    for c in range(q, 6):
                        H[q, c] += dH[a, q, c]
            _solve_twist(H, g, shift_rtol, L, V, rV, tmp)
            acc = 0.0
            for i in range(n):
                a = point_atoms[pt, i]
                acc += mask[j, i] * _residual(nc_at[a], Q_at[a], F_at[a], phi_at[a], V, rho, lam)
            cost[pt] += acc
    return cost


@_jit
def fit_stats_kernel(rr, cd, Cf, Wi, Wf, d, nw, ctype, Hp, w, want_hat, diag):
    """Statistics of the per-sample least-squares fit of object twist and contact velocities (whitened design
    ``X = [A | B_1 … B_n]``, ``B_i = W_i Ψ_i``) at the contacts ``d, nw (m,n,3)`` (world), for
    :func:`kincontact.identify._fit_operators`: the hat matrix's diagonal ``(m,n,6)``, per finger
    ``Σ_samples tr(B_i C_ii B_iᵀ)`` and the fitted energy ``Σ_samples |B_i w_i|²`` ``(n,)``, from ``Hp (m,6,6)``
    the pseudo-inverse of the object-twist normal matrix and ``w (m,n,3)`` the fitted contact velocities (padded);
    without ``want_hat`` the hat diagonal is left zero. ``rr, cd, Cf, Wi, Wf, diag``: :class:`Prepared`'s.

    In the constraint form (module docstring; ``N = Φ W⁻¹``, ``P = Nᵀ Q N``, ``P A = W⁻ᵀ Φᵀ Q F``): the hat diagonal
    is ``1 − diag(Nᵀ (Q − Q F H⁺ Fᵀ Q) N)`` and ``tr(B_i C_ii B_iᵀ) = k_i + tr(A H⁺ Aᵀ) − tr(F H⁺ Fᵀ Q)``."""
    m, n = d.shape[0], d.shape[1]
    hat = np.zeros((m, n, 6))
    noise = np.zeros(n)
    energy = np.zeros(n)
    Phi = np.zeros((4, 6))
    Q = np.zeros((4, 4))
    F = np.zeros((4, 6))
    S = np.empty((4, 6))
    L = np.empty((4, 6))
    T = np.zeros((3, 2))
    Psi = np.zeros((6, 3))
    FH = np.empty((4, 6))
    Mf = np.empty((4, 4))
    Nb = np.empty((4, 6))
    x = np.empty(6)
    pw = np.empty(6)
    for j in range(m):
        H = Hp[j]
        for i in range(n):
            ct = ctype[i]
            k = _n_free(ct)
            jd, idg = (j, i) if diag else (0, 0)
            jf, idf = (0, 0) if diag else (j, i)
            cdi, Ci, ri = cd[jd, idg], Cf[jf, idf], rr[j, i]
            nc = _constraint_terms(ct, d[j, i], nw[j, i], cdi, Ci, ri, diag, T, Phi, Q, F, S, L)
            for a in range(nc):  # F H+, M = F H+ F^T
                for c in range(6):
                    acc = 0.0
                    for q in range(6):
                        acc += F[a, q] * H[q, c]
                    FH[a, c] = acc
            trMQ = 0.0
            for a in range(nc):
                for c in range(nc):
                    acc = 0.0
                    for q in range(6):
                        acc += FH[a, q] * F[c, q]
                    Mf[a, c] = acc
                    trMQ += acc * Q[c, a]
            trA = 0.0  # tr(A H+ A^T) over the rows of A = W X
            Wm = Wf[jf, idf]
            for q in range(6):
                if diag:  # row q of X: (e_q, -(e_q x r)) for q < 3, e_q otherwise
                    acc = H[q, q]
                    if q < 3:
                        x[0], x[1], x[2] = 0.0, 0.0, 0.0
                        x[q] = 1.0
                        x3, x4, x5 = x[2] * ri[1] - x[1] * ri[2], x[0] * ri[2] - x[2] * ri[0], x[1] * ri[0] - x[0] * ri[1]
                        acc += 2.0 * (H[q, 3] * x3 + H[q, 4] * x4 + H[q, 5] * x5)
                        acc += H[3, 3] * x3 * x3 + H[4, 4] * x4 * x4 + H[5, 5] * x5 * x5
                        acc += 2.0 * (H[3, 4] * x3 * x4 + H[3, 5] * x3 * x5 + H[4, 5] * x4 * x5)
                    trA += acc / cdi[q]
                    continue
                for c in range(3):
                    x[c] = Wm[q, c]
                x[3] = Wm[q, 3] - (Wm[q, 1] * ri[2] - Wm[q, 2] * ri[1])
                x[4] = Wm[q, 4] - (Wm[q, 2] * ri[0] - Wm[q, 0] * ri[2])
                x[5] = Wm[q, 5] - (Wm[q, 0] * ri[1] - Wm[q, 1] * ri[0])
                acc = 0.0
                for a in range(6):
                    acc2 = 0.0
                    for c in range(6):
                        acc2 += H[a, c] * x[c]
                    acc += x[a] * acc2
                trA += acc
            noise[i] += k + trA - trMQ
            free_basis_kernel(ct, d[j, i], nw[j, i], T, Psi)
            for a in range(6):
                acc = 0.0
                for c in range(k):
                    acc += Psi[a, c] * w[j, i, c]
                pw[a] = acc
            en = 0.0
            for a in range(6):
                if diag:
                    en += pw[a] * pw[a] / cdi[a]
                else:
                    acc = 0.0
                    for c in range(6):
                        acc += Wm[a, c] * pw[c]
                    en += acc * acc
            energy[i] += en
            if want_hat:
                for a in range(nc):  # S <- Q - Q M Q
                    for c in range(nc):
                        acc = 0.0
                        for q in range(nc):
                            acc2 = 0.0
                            for r in range(nc):
                                acc2 += Mf[q, r] * Q[r, c]
                            acc += Q[a, q] * acc2
                        S[a, c] = Q[a, c] - acc
                if diag:
                    for a in range(6):
                        x[a] = np.sqrt(cdi[a])
                for b in range(nc):  # N = Phi W^-1
                    for a in range(6):
                        if diag:
                            Nb[b, a] = Phi[b, a] * x[a]
                        else:
                            acc = 0.0
                            for q in range(6):
                                acc += Phi[b, q] * Wi[j, i, q, a]
                            Nb[b, a] = acc
                for a in range(6):
                    acc = 0.0
                    for b in range(nc):
                        acc2 = 0.0
                        for c in range(nc):
                            acc2 += S[b, c] * Nb[c, a]
                        acc += Nb[b, a] * acc2
                    hat[j, i, a] = 1.0 - acc
    return hat, noise, energy


@_inl
def _gauss_frame(kind, par, s, F, c, nt, dc, dn, J3, S3, E3, E, need_j):
    """``Surface.gauss_frame`` of a built-in surface at unit ray direction ``s (3,)`` into ``F (3, 3)`` (columns x, y, z
    in tip coordinates; the identity at the apex, where the frame is undefined): ``x`` along ``∂f/∂u1 = (df/ds)
    (−s_y, s_x, 0)`` (the longitude's derivative; ``df/ds`` on that tangent vector is ``dc Eᵀ``, ``dc`` the point's
    derivative along the tangent basis ``E``) without its normal part, ``z`` the outward normal, ``y = z × x``.
    ``need_j``: True (a run-time value, see :func:`sample_sv_kernel`); the others scratch."""
    for a in range(3):
        for b in range(3):
            F[a, b] = 1.0 if a == b else 0.0
    if not np.hypot(s[0], s[1]) > 1e-9:
        return
    surface_kernel(kind, par, s, c, nt, dc, dn, need_j, J3, S3, E3)
    tangent_basis_kernel(s, E)
    e0 = -s[1] * E[0, 0] + s[0] * E[1, 0]  # Eᵀ (−s_y, s_x, 0)
    e1 = -s[1] * E[0, 1] + s[0] * E[1, 1]
    f0 = dc[0, 0] * e0 + dc[0, 1] * e1
    f1 = dc[1, 0] * e0 + dc[1, 1] * e1
    f2 = dc[2, 0] * e0 + dc[2, 1] * e1
    z0, z1, z2 = nt[0], nt[1], nt[2]
    dot = f0 * z0 + f1 * z1 + f2 * z2
    x0, x1, x2 = f0 - dot * z0, f1 - dot * z1, f2 - dot * z2
    nr = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / nr, x1 / nr, x2 / nr
    F[0, 0], F[1, 0], F[2, 0] = x0, x1, x2
    F[0, 1], F[1, 1], F[2, 1] = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    F[0, 2], F[1, 2], F[2, 2] = z0, z1, z2


@_jit
def contact_velocity_kernel(R, d, nw, ctype, w, s, skind, spar, F_given):
    """Relative twists object − finger ``(m,n,6)`` in the contact (Gauss) frames ``R F`` (``LOCAL``: velocity at the
    contact point, then angular velocity), from the contacts ``d, nw (m,n,3)`` (world), the fitted contact velocities
    ``w (m,n,3)`` (padded) and the Gauss frames ``F`` at the ray directions ``s (n,3)`` (tip coordinates; computed
    here for the built-in surfaces, ``skind``, ``spar``: :class:`Prepared`'s; ``F_given (n,3,3)`` for ``SURF_GIVEN``
    ones): :func:`kincontact.identify._contact_velocities`'s numbers (the model is ``z = A V + W Ψ w``, so object −
    tip is ``−Ψ w`` at the tip origin)."""
    m, n = d.shape[0], d.shape[1]
    out = np.empty((m, n, 6))
    Psi = np.zeros((6, 3))
    T = np.zeros((3, 2))
    rel = np.empty(6)
    loc = np.empty(3)
    F = np.empty((n, 3, 3))
    c3 = np.empty(3)
    n3 = np.empty(3)
    dc = np.zeros((3, 2))
    dn = np.zeros((3, 2))
    J3 = np.empty((3, 3))
    S3 = np.empty((3, 3))
    E3 = np.empty((3, 2))
    E = np.empty((3, 2))
    need_j = n > 0  # True, as a run-time value (see sample_sv_kernel)
    for i in range(n):
        if skind[i] == SURF_GIVEN:
            for a in range(3):
                for b in range(3):
                    F[i, a, b] = F_given[i, a, b]
        else:
            _gauss_frame(skind[i], spar[i], s[i], F[i], c3, n3, dc, dn, J3, S3, E3, E, need_j)
    for j in range(m):
        for i in range(n):
            free_basis_kernel(ctype[i], d[j, i], nw[j, i], T, Psi)
            k = _n_free(ctype[i])
            for a in range(6):
                acc = 0.0
                for c in range(k):
                    acc -= Psi[a, c] * w[j, i, c]
                rel[a] = acc
            dj = d[j, i]
            rel[0] += rel[4] * dj[2] - rel[5] * dj[1]
            rel[1] += rel[5] * dj[0] - rel[3] * dj[2]
            rel[2] += rel[3] * dj[1] - rel[4] * dj[0]
            Rm, Fi = R[j, i], F[i]
            for h in range(2):
                for a in range(3):
                    loc[a] = Rm[0, a] * rel[3 * h] + Rm[1, a] * rel[3 * h + 1] + Rm[2, a] * rel[3 * h + 2]
                for a in range(3):
                    out[j, i, 3 * h + a] = Fi[0, a] * loc[0] + Fi[1, a] * loc[1] + Fi[2, a] * loc[2]
    return out


@_inl
def _singular_values(At, sv, R, nrm):
    """Singular values of the ``(r, c)`` matrix whose transpose is ``At (c, r)`` (``r ≥ c``; overwritten), decreasing,
    into ``sv (c,)``; ``R (c, c)``, ``nrm (c,)`` scratch. Householder QR with column pivoting, then one-sided Jacobi
    (Hestenes) rotations of ``R``'s rows, i.e. of ``Rᵀ``'s columns, until they are orthogonal to round-off (the
    pivoted QR makes that converge in a few sweeps; the singular values are as accurate as LAPACK's, relative to the
    largest, also the small ones a rank test counts)."""
    c, r = At.shape[0], At.shape[1]
    for q in range(c):
        acc = 0.0
        for k in range(r):
            acc += At[q, k] * At[q, k]
        nrm[q] = acc
    for kk in range(c):
        p = kk
        for q in range(kk + 1, c):
            if nrm[q] > nrm[p]:
                p = q
        if p != kk:
            for k in range(r):
                At[kk, k], At[p, k] = At[p, k], At[kk, k]
            nrm[kk], nrm[p] = nrm[p], nrm[kk]
        xn = 0.0
        for k in range(kk, r):
            xn += At[kk, k] * At[kk, k]
        xn = np.sqrt(xn)
        if xn > 0.0:
            alpha = -xn if At[kk, kk] >= 0.0 else xn
            At[kk, kk] -= alpha  # the Householder vector v = x - alpha e1 in At[kk, kk:]
            vv = 0.0
            for k in range(kk, r):
                vv += At[kk, k] * At[kk, k]
            for q in range(kk + 1, c):
                acc = 0.0
                for k in range(kk, r):
                    acc += At[kk, k] * At[q, k]
                fac = 2.0 * acc / vv
                for k in range(kk, r):
                    At[q, k] -= fac * At[kk, k]
            At[kk, kk] = alpha
        for q in range(kk + 1, c):
            acc = 0.0
            for k in range(kk + 1, r):
                acc += At[q, k] * At[q, k]
            nrm[q] = acc
    for i in range(c):  # R (upper triangular) row by row: R[i, q] = At[q, i]
        for q in range(c):
            R[i, q] = At[q, i] if q >= i else 0.0
    for _sweep in range(60):
        rotated = False
        for p in range(c - 1):
            for q in range(p + 1, c):
                al = 0.0
                be = 0.0
                ga = 0.0
                for k in range(c):
                    al += R[p, k] * R[p, k]
                    be += R[q, k] * R[q, k]
                    ga += R[p, k] * R[q, k]
                if ga == 0.0 or abs(ga) <= 1e-15 * np.sqrt(al * be):
                    continue
                rotated = True
                zeta = (be - al) / (2.0 * ga)
                tn = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / np.sqrt(1.0 + tn * tn)
                sn = cs * tn
                for k in range(c):
                    a_, b_ = R[p, k], R[q, k]
                    R[p, k] = cs * a_ - sn * b_
                    R[q, k] = sn * a_ + cs * b_
        if not rotated:
            break
    for q in range(c):
        acc = 0.0
        for k in range(c):
            acc += R[q, k] * R[q, k]
        sv[q] = np.sqrt(acc)
    for q in range(1, c):  # decreasing, by insertion (a few values; numba's sort would compile a quicksort)
        v = sv[q]
        p = q - 1
        while p >= 0 and sv[p] < v:
            sv[p + 1] = sv[p]
            p -= 1
        sv[p + 1] = v


@_jit
def sample_sv_kernel(R, rr, cd, Cf, Wi, mask, ctype, skind, spar, diag, s, d, nw, w, Hp, pick, tol, bound):
    """Singular values ``(k, 2n)`` (decreasing) of single samples' Jacobians of the whitened residual (``(6n, 2n)``
    each, :func:`kincontact.measure.evaluate`'s ``J`` of the samples ``pick (k,)``) at the ray directions ``s (n,3)``,
    from the exact evaluation's ``d, nw (m,n,3)``, ``w (m,n,3)`` (padded) and ``Hp (m,6,6)`` (:func:`normal_terms_kernel`
    with ``exact``; built-in surfaces only; the other arrays :class:`Prepared`'s), how many samples were done and the
    largest number of singular values above ``tol`` among them: the samples are taken in order until one has ``bound``
    above it (a rank no sample can exceed: the rest cannot raise the largest; the rows not done are zeros).

    In the constraint form (module docstring): column ``(i, a)`` is ``−(P h − P A t)``, on finger ``k``'s rows
    ``mk W⁻ᵀ Φᵀ (Q F t − δ_ik μ)`` with ``μ = Q Φ h``, ``t = H⁺ Uᵀ``, ``U = mk Fᵀ μ`` (the object twist's step is the
    rank-revealing one, ``evaluate(exact_rank=True)``'s). The singular values by :func:`_singular_values`."""
    n = s.shape[0]
    n2 = 2 * n
    k = pick.shape[0]
    c_tip = np.empty((n, 3))
    n_tip = np.empty((n, 3))
    dc_tip = np.zeros((n, 3, 2))
    dn_tip = np.zeros((n, 3, 2))
    J3 = np.empty((3, 3))
    S3 = np.empty((3, 3))
    E3 = np.empty((3, 2))
    need_j = n > 0  # True, as a run-time value: a literal would compile another specialisation of the surface kernel
    for i in range(n):
        surface_kernel(skind[i], spar[i], s[i], c_tip[i], n_tip[i], dc_tip[i], dn_tip[i], need_j, J3, S3, E3)
    Phi = np.zeros((n, 4, 6))
    Q = np.zeros((n, 4, 4))
    F = np.zeros((n, 4, 6))
    T = np.zeros((n, 3, 2))
    ncf = np.empty(n, dtype=np.int64)
    Sc = np.empty((4, 6))
    Lc = np.empty((4, 6))
    dd = np.empty(3)
    dn = np.empty(3)
    h = np.empty(6)
    mu = np.zeros((n2, 4))
    U = np.empty((n2, 6))
    t = np.empty((6, n2))
    x = np.empty(4)
    y = np.empty(6)
    Ft = np.empty(4)
    Jt = np.empty((n2, 6 * n))  # the sample's Jacobian, transposed (a column per row)
    Rs = np.empty((n2, n2))
    nrm = np.empty(n2)
    sv = np.zeros((k, n2))
    most = 0
    for g in range(k):
        j = pick[g]
        for i in range(n):
            jd, idg = (j, i) if diag else (0, 0)
            jf, idf = (0, 0) if diag else (j, i)
            ncf[i] = _constraint_terms(ctype[i], d[j, i], nw[j, i], cd[jd, idg], Cf[jf, idf], rr[j, i], diag, T[i], Phi[i], Q[i], F[i],
                                       Sc, Lc)
        for i in range(n):
            nc = ncf[i]
            Rm = R[j, i]
            mk = mask[j, i]
            for a in range(2):
                col = 2 * i + a
                for q in range(3):
                    dd[q] = Rm[q, 0] * dc_tip[i, 0, a] + Rm[q, 1] * dc_tip[i, 1, a] + Rm[q, 2] * dc_tip[i, 2, a]
                    dn[q] = Rm[q, 0] * dn_tip[i, 0, a] + Rm[q, 1] * dn_tip[i, 1, a] + Rm[q, 2] * dn_tip[i, 2, a]
                dpsi_w_kernel(ctype[i], d[j, i], nw[j, i], T[i], w[j, i], dd, dn, h)
                for q in range(nc):  # psi = Phi h, mu = Q psi
                    acc = 0.0
                    for c in range(6):
                        acc += Phi[i, q, c] * h[c]
                    x[q] = acc
                for q in range(nc):
                    acc = 0.0
                    for r in range(nc):
                        acc += Q[i, q, r] * x[r]
                    mu[col, q] = acc
                for c in range(6):
                    acc = 0.0
                    for q in range(nc):
                        acc += F[i, q, c] * mu[col, q]
                    U[col, c] = mk * acc
        for c in range(n2):  # t = H+ U^T
            for a in range(6):
                acc = 0.0
                for q in range(6):
                    acc += Hp[j, a, q] * U[c, q]
                t[a, c] = acc
        for f in range(n):
            nc = ncf[f]
            mk = mask[j, f]
            for c in range(n2):
                for q in range(nc):  # F t
                    acc = 0.0
                    for r in range(6):
                        acc += F[f, q, r] * t[r, c]
                    Ft[q] = acc
                for q in range(nc):  # x = Q F t - delta mu
                    acc = 0.0
                    for r in range(nc):
                        acc += Q[f, q, r] * Ft[r]
                    x[q] = acc - (mu[c, q] if c // 2 == f else 0.0)
                for a in range(6):  # y = Phi^T x
                    acc = 0.0
                    for q in range(nc):
                        acc += Phi[f, q, a] * x[q]
                    y[a] = acc
                for a in range(6):  # rows: mk W^-T y
                    if diag:
                        Jt[c, 6 * f + a] = mk * np.sqrt(cd[j, f, a]) * y[a]
                    else:
                        acc = 0.0
                        for q in range(6):
                            acc += Wi[j, f, q, a] * y[q]
                        Jt[c, 6 * f + a] = mk * acc
        _singular_values(Jt, sv[g], Rs, nrm)
        above = 0
        for q in range(n2):
            if sv[g, q] > tol:
                above += 1
        most = max(most, above)
        if above >= bound:
            return sv, g + 1, most
    return sv, k, most


@_inl
def _covariances(s, dc, C):
    """The contacts' covariances from ``C (2n, 2n)``, the tangent steps' (only the diagonal 2x2 blocks are read): the
    contact points' ``dc Cᵢ dcᵀ (n,3,3)`` (``dc (n,3,2)`` the points' derivatives, tip coordinates) and the chart
    parameters' ``Ju Cᵢ Juᵀ (n,2,2)`` with ``Ju = (du/ds) E`` (``E`` the steps' tangent basis at ``s (n,3)``; NaN at the
    poles, as :func:`kincontact.identify._u_jacobian`)."""
    n = s.shape[0]
    pc = np.empty((n, 3, 3))
    uc = np.empty((n, 2, 2))
    E = np.empty((3, 2))
    du = np.empty((2, 3))
    Ju = np.empty((2, 2))
    M = np.empty((3, 2))
    for i in range(n):
        c00, c01, c10, c11 = C[2 * i, 2 * i], C[2 * i, 2 * i + 1], C[2 * i + 1, 2 * i], C[2 * i + 1, 2 * i + 1]
        for a in range(3):  # (dc C_i) dc^T
            M[a, 0] = dc[i, a, 0] * c00 + dc[i, a, 1] * c10
            M[a, 1] = dc[i, a, 0] * c01 + dc[i, a, 1] * c11
        for a in range(3):
            for b in range(3):
                pc[i, a, b] = M[a, 0] * dc[i, b, 0] + M[a, 1] * dc[i, b, 1]
        x, yy, zc = s[i, 0], s[i, 1], s[i, 2]
        rxy2 = x * x + yy * yy
        rxy = np.sqrt(rxy2)
        if rxy >= 1e-9:
            du[0, 0], du[0, 1], du[0, 2] = -yy / rxy2, x / rxy2, 0.0
            du[1, 0], du[1, 1], du[1, 2] = zc * x / rxy, zc * yy / rxy, -rxy
        else:
            for a in range(2):
                for b in range(3):
                    du[a, b] = np.nan
        tangent_basis_kernel(s[i], E)
        for a in range(2):
            for b in range(2):
                Ju[a, b] = du[a, 0] * E[0, b] + du[a, 1] * E[1, b] + du[a, 2] * E[2, b]
        for a in range(2):  # (Ju C_i) Ju^T
            M[a, 0] = Ju[a, 0] * c00 + Ju[a, 1] * c10
            M[a, 1] = Ju[a, 0] * c01 + Ju[a, 1] * c11
        for a in range(2):
            for b in range(2):
                uc[i, a, b] = M[a, 0] * Ju[b, 0] + M[a, 1] * Ju[b, 1]
    return pc, uc


@_jit
def determined_kernel(Q, lam, sigma2, dc, sizes, null_thr, max_std, s):
    """What the information ``JᵀJ = Q diag(lam) Qᵀ`` (``Q (2n, 2n)``, ``lam (2n,)`` decreasing) determines, for
    :func:`kincontact.identify._determined`: direction ``k`` is undetermined when ``lam_k ≤ null_thr`` or, for some
    contact ``i``, the point's standard deviation along it, ``√(σ²/lam_k) |dc_i Q_ik|`` (``dc (n,3,2)`` the points'
    derivatives), exceeds ``max_std · sizes_i`` (always when ``lam_k ≤ 0``); a contact is not identifiable when an
    undetermined direction moves it (``|Q_ik|² > 0.05``). Returns ``(undetermined (2n,), identifiable (n,), the
    undetermined directions' point motions (k, n, 3)`` (each unit overall), and the contacts' covariances
    (:func:`_covariances`) from the pseudo-inverse ``σ² Σ_determined Q_k Q_kᵀ / lam_k`` at the ray directions ``s (n, 3)``."""
    n2 = Q.shape[0]
    n = n2 // 2
    undet = np.zeros(n2, dtype=np.bool_)
    ident = np.ones(n, dtype=np.bool_)
    dirs = np.zeros((n2, n, 3))
    pm = np.empty((n, 3))
    nd = 0
    for k in range(n2):
        lk = lam[k]
        und = lk <= null_thr
        for i in range(n):
            nrm2 = 0.0
            for a in range(3):
                pm[i, a] = dc[i, a, 0] * Q[2 * i, k] + dc[i, a, 1] * Q[2 * i + 1, k]
                nrm2 += pm[i, a] * pm[i, a]
            std = np.sqrt(sigma2 / lk) * np.sqrt(nrm2) if lk > 0 else np.inf
            if std > max_std * sizes[i]:
                und = True
        if not und:
            continue
        undet[k] = True
        tot = 0.0
        for i in range(n):
            if Q[2 * i, k] ** 2 + Q[2 * i + 1, k] ** 2 > 0.05:
                ident[i] = False
            for a in range(3):
                tot += pm[i, a] * pm[i, a]
        tot = max(np.sqrt(tot), 1e-300)
        for i in range(n):
            for a in range(3):
                dirs[nd, i, a] = pm[i, a] / tot
        nd += 1
    C = np.zeros((n2, n2))
    for k in range(n2):
        if undet[k]:
            continue
        f = sigma2 / lam[k]
        for a in range(n2):
            qa = Q[a, k] * f
            for b in range(n2):
                C[a, b] += qa * Q[b, k]
    pc, uc = _covariances(s, dc, C)
    return undet, ident, dirs[:nd], pc, uc


@_jit
def hf_noise_kernel(x, orders):
    """:func:`kincontact.noise.hf_noise_std` of the columns of ``x (m, c)`` (uniformly sampled): per column the
    smallest over the difference orders ``k`` of ``orders`` (with ``m ≥ k + 8``) of ``1.4826 · MAD(Δᵏx) / √C(2k, k)``;
    NaN where no order applies or the value is not finite. The differences are taken as ``numpy.diff``'s, one order
    at a time, and the medians as ``numpy.median``'s, so the numbers are the same."""
    m, c = x.shape[0], x.shape[1]
    best = np.full(c, np.inf)
    d = np.empty(m)
    dev = np.empty(m)
    for k in orders:
        if m < k + 8:
            continue
        binom = 1.0
        for q in range(k):  # C(2k, k), exact in floating point at these orders
            binom = binom * (2 * k - q) / (q + 1)
        scale = np.sqrt(binom)
        L = m - k
        for col in range(c):
            for j in range(m):
                d[j] = x[j, col]
            for _ in range(k):
                for j in range(m - 1):
                    d[j] = d[j + 1] - d[j]
            med = np.median(d[:L])
            for j in range(L):
                dev[j] = abs(d[j] - med)
            v = 1.4826 * np.median(dev[:L]) / scale
            if np.isnan(v) or np.isnan(best[col]):  # as numpy.minimum
                best[col] = np.nan
            elif v < best[col]:
                best[col] = v
    for col in range(c):
        if not np.isfinite(best[col]):
            best[col] = np.nan
    return best
