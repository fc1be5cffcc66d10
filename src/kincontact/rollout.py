"""The window estimator's rollout: contacts carried through a window of samples, with forward sensitivities.

A rollout starts from ray directions ``s₀ (n, 3)`` (tip coordinates) and object curvatures ``κ (n)`` (1/m) at
the window's first sample and, at every sample ``j`` of the window,

1. evaluates the sample's inconsistency at the current contacts (:func:`kincontact.measure.evaluate`: per-finger
   projectors, object twist ``V``, whitened residual ``e``; the sample's mask and robust weight applied),
2. takes the relative twist object − tip at each contact (:func:`kincontact.measure.relative_twists`,
   tip axes; its linear part zeroed for sliding contacts) and Montana's rolling rate of the contact over the
   tip (:func:`kincontact.contact.rolling_rates` with the object's shape operator ``κ (I − n nᵀ)``),
3. steps the contact to the next sample: two-step Adams–Bashforth (Euler on the first step),
   ``s ← normalise(c + ċ Δt)`` with ``c`` the contact point.

With ``ds0 (n, 3, D)`` and ``dkappa (n, D)`` (the derivatives of ``s₀`` and ``κ`` with respect to ``D``
parameters ``θ``) the same pass carries the **forward sensitivities**: ``ds_k = ∂s_k/∂θ (n, 3, D)`` and
``de_k = ∂e_k/∂θ (n, 6, D)`` at every sample, by differentiating each step above exactly (the object twist's
variable projection with its full Golub–Pereyra derivative, the surfaces' shape operators to third order
of the implicit function, the rank-revealing 2x2 pseudo-inverse of the relative curvature in closed form).
One pass thus gives the window's residual, its exact Jacobian and the transport map of the state to any
sample. ``tests/test_rollout.py`` checks the sensitivities against central differences.

:func:`rollout` runs the compiled kernel (:func:`rollout_kernel`, numba) unless ``KINCONTACT_KERNELS=numpy``
selects the numpy reference here (:func:`rollout_numpy`); both agree to round-off. The kernel organises the same
derivatives for fewer operations per parameter: the free basis's derivative enters the object twist's only
through a 6x6 map of the contact's and normal's derivatives built once per sample and finger, and the relative
curvature's derivative through its 2x2 projection. The kernel evaluates the
built-in surfaces (sphere, ellipsoid, capsule) itself; a scene with any other surface runs the reference
(whose shape-operator derivative is then a central difference along the surface).

Conventions: ``docs/conventions.md`` (twists ``LOCAL_WORLD_ALIGNED``, SI units).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ._linalg import EYE3, EYE6, cross, inv_small
from .contact import CURVATURE_RCOND, ContactType, free_basis_and_tangent
from .kernels import CT_ROLLING, CT_ROLLING_TWIST, SURF_ELLIPSOID, SURF_SPHERE, backend, scene_codes, tangent_basis_kernel
from .measure import SHIFT_RTOL, Problem
from .surfaces import Capsule, Ellipsoid, Sphere, Surface, tangent_basis

__all__ = ["RolloutData", "Trajectory", "rollout", "rollout_numpy", "rollout_kernel"]

_TINY = np.finfo(float).tiny


@dataclass
class RolloutData:
    """A log's per-sample arrays in the rollout's layout (built once per log; float64, C-contiguous).

    ``t (m,)`` s; ``R (m, n, 3, 3)`` world ← tip; ``p (m, n, 3)`` tip origins (m, world); ``centroid (m, 3)``
    their mean; ``A, W (m, n, 6, 6)``, ``z (m, n, 6)`` as in :class:`kincontact.measure.Problem` (unweighted);
    ``twists (m, n, 6)`` the tips' ``LOCAL_WORLD_ALIGNED`` twists; ``mask (m, n)`` in {0, 1} (fingers left out
    of a sample's object twist) and ``weight (m, n)`` in (0, 1] (robust weights: the whitening scaled by
    √weight), both mutable: the estimator updates them between rollouts.
    """

    t: np.ndarray
    R: np.ndarray
    p: np.ndarray
    centroid: np.ndarray
    A: np.ndarray
    W: np.ndarray
    z: np.ndarray
    twists: np.ndarray
    mask: np.ndarray
    weight: np.ndarray
    surfaces: tuple
    contact_types: tuple
    sliding: np.ndarray
    """``(n,)`` 1 for sliding contacts (the relative twist's linear part drives the contact), else 0."""

    @classmethod
    def from_problem(cls, pb: Problem, t: np.ndarray, twists: np.ndarray) -> "RolloutData":
        """From a problem (:meth:`kincontact.measure.Problem.from_log`), its times ``t (m,)`` and tip twists ``(m, n, 6)``."""
        f = np.ascontiguousarray
        m, n = pb.m, pb.n
        sc = pb.scene
        sliding = np.array([ContactType.parse(c) is ContactType.SLIDING for c in sc.contact_types], dtype=float)
        return cls(
            f(t, dtype=float), f(pb.R, dtype=float), f(pb.r + pb.centroid[:, None, :], dtype=float), f(pb.centroid, dtype=float),
            f(pb.A, dtype=float), f(pb.W, dtype=float), f(pb.z, dtype=float), f(twists, dtype=float),
            np.ones((m, n)), np.ones((m, n)), tuple(sc.surfaces), tuple(sc.contact_types), sliding,
        )

    @property
    def n(self) -> int:
        return self.R.shape[1]


@dataclass
class Trajectory:
    """One rollout over the ``W`` samples of a window (state recorded at each sample before its step).

    ``residual (W, n, 6)`` whitened (mask and robust weight applied); ``s (W, n, 3)`` ray directions (tip);
    ``V (W, 6)`` object twist (world axes, linear part at the sample's centroid); ``Hf (W, n, 6, 6)``, ``gf (W, n,
    6)``, ``cf (W, n)`` the per-finger parts of the object-twist normal equations (as in
    :class:`kincontact.measure.Evaluation`, for the consistency tests); with sensitivities ``ds (W, n, 3, D)``
    and ``dresidual (W, n, 6, D)`` their derivatives with respect to the parameters (else ``None``).
    """

    residual: np.ndarray
    s: np.ndarray
    V: np.ndarray
    Hf: np.ndarray
    gf: np.ndarray
    cf: np.ndarray
    ds: np.ndarray | None = None
    dresidual: np.ndarray | None = None


def rollout(data: RolloutData, idx: np.ndarray, s0: np.ndarray, kappa: np.ndarray, ds0=None, dkappa=None) -> Trajectory:
    """Carry the contacts ``s0 (n, 3)`` (unit ray directions, tip coordinates) at sample ``idx[0]`` through
    the samples ``idx`` (increasing) with object curvatures ``kappa (n,)`` (1/m); each step uses the sample's
    own twists over the time to the next index. With ``ds0 (n, 3, D)`` (tangent to ``s0``) and ``dkappa (n,
    D)``: the forward sensitivities too. Compiled unless ``KINCONTACT_KERNELS=numpy`` (module docstring)."""
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    s0 = np.ascontiguousarray(s0, dtype=float)
    kappa = np.ascontiguousarray(kappa, dtype=float)
    n = data.n
    want = ds0 is not None
    ds0 = np.zeros((n, 3, 0)) if ds0 is None else np.ascontiguousarray(ds0, dtype=float)
    dkappa = np.zeros((n, ds0.shape[2])) if dkappa is None else np.ascontiguousarray(dkappa, dtype=float)
    ct, kind, par, todo, _ = scene_codes(data.surfaces, data.contact_types)
    if backend() == "numba" and not todo.size:
        out = rollout_kernel(
            data.t, data.R, data.p, data.centroid, data.A, data.W, data.z, data.twists, data.mask, data.weight,
            ct, kind, par, data.sliding, idx, s0, kappa, ds0, dkappa, CURVATURE_RCOND, SHIFT_RTOL,
        )
        res, s, V, Hf, gf, cf, ds, de = out
        return Trajectory(res, s, V, Hf, gf, cf, ds if want else None, de if want else None)
    return rollout_numpy(data, idx, s0, kappa, ds0 if want else None, dkappa if want else None)


# ---- the numpy reference --------------------------------------------------------------------------------
def _shape_derivative(surf: Surface, s: np.ndarray, p: np.ndarray, dp: np.ndarray, S: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Directional derivatives ``(3, 3, D)`` of the shape operator at the surface point ``p (3,)`` along the
    surface steps ``dp (3, D)`` (tip coordinates; ``S`` the shape operator there, ``s`` the ray direction).

    Closed forms for the built-in surfaces (``S = P Hφ P / |∇φ|`` differentiated, with the third derivative
    of each implicit function); any other surface by a central difference along the ray directions."""
    D = dp.shape[1]
    if type(surf) not in (Sphere, Ellipsoid, Capsule):  # no third derivative: a central difference
        out = np.empty((3, 3, D))
        J = surf.point_jacobian(s)
        Jp = np.linalg.pinv(J)  # surface step -> ray-direction step (tangent)
        for k in range(D):
            ds = Jp @ dp[:, k]
            sp, sm = s + h * ds, s - h * ds
            sp, sm = sp / np.linalg.norm(sp), sm / np.linalg.norm(sm)
            out[:, :, k] = (surf.shape_operator(surf.point(sp)) - surf.shape_operator(surf.point(sm))) / (2 * h)
        return out
    g = surf.grad(p)
    Hs = surf.hess(p)
    gn = np.sqrt(g @ g)
    nrm = g / gn
    if type(surf) is Sphere:  # S = (I - n n^T) / r, n = p / r
        dn = dp / surf.radius
        return -(dn[:, None, :] * nrm[None, :, None] + nrm[:, None, None] * dn[None, :, :]) / surf.radius
    if type(surf) is Ellipsoid:
        ia = 1.0 / surf.semi_axes
        y = p * ia
        ry = np.sqrt(y @ y)
        u = y / ry
        dy = dp * ia[:, None]
        dry = u @ dy  # (D,)
        du = (dy - u[:, None] * dry) / ry
        base = (EYE3 - np.outer(u, u))[:, :, None]
        dHn = -(du[:, None, :] * u[None, :, None] + u[:, None, None] * du[None, :, :]) / ry - base * (dry / ry**2)
        dH = dHn * (ia[:, None] * ia[None, :])[:, :, None]
    else:  # capsule: g = (p - q) / |p - q|, q the nearest axis point
        assert isinstance(surf, Capsule)
        hl = surf.half_length
        gv = p.copy()
        gv[2] -= np.clip(p[2], -hl, hl)
        gg = np.sqrt(gv @ gv)
        u = gv / gg
        dg = dp.copy()
        if abs(p[2]) < hl:
            dg[2] = 0.0
        dgg = u @ dg
        du = (dg - u[:, None] * dgg) / gg
        dH = -(du[:, None, :] * u[None, :, None] + u[:, None, None] * du[None, :, :]) / gg - Hs[:, :, None] * (dgg / gg)
    dgv = np.einsum("ij,jd->id", Hs, dp)  # d(grad)
    dgn = nrm @ dgv
    dn = (dgv - nrm[:, None] * dgn) / gn
    P = EYE3 - np.outer(nrm, nrm)
    dP = -(dn[:, None, :] * nrm[None, :, None] + nrm[:, None, None] * dn[None, :, :])
    PH = P @ Hs
    out = (np.einsum("ijd,jk->ikd", dP, Hs @ P) + np.einsum("ij,jkd,kl->ild", P, dH, P) + np.einsum("ij,jkd->ikd", PH, dP)) / gn
    return out - S[:, :, None] * (dgn / gn)


def _pinv2(a, b, d, rcond):
    """The closed-form pseudo-inverse of the symmetric 2x2 ``[[a, b], [b, d]]`` as in
    :func:`kincontact.contact.relative_curvature_pinv`: ``(kind, Kp)``, kind 2 both eigenvalues kept, 1 the larger
    only, 0 none."""
    mean = 0.5 * (a + d)
    rad = np.hypot(0.5 * (a - d), b)
    big, small = (mean + rad, mean - rad) if mean >= 0 else (mean - rad, mean + rad)
    if abs(small) > rcond * abs(big):
        return 2, np.array([[d, -b], [-b, a]]) / (a * d - b * b), (mean, rad, big, small)
    if abs(big) > 0:
        proj = (np.array([[a, b], [b, d]]) - small * np.eye(2)) / (big - small)
        return 1, proj / big, (mean, rad, big, small)
    return 0, np.zeros((2, 2)), (mean, rad, big, small)


def _dpinv2(kind, Kp, aux, a, b, d, da, db, dd):
    """Directional derivatives ``(2, 2, D)`` of :func:`_pinv2` along ``(da, db, dd) (D,)``."""
    dK = np.array([[da, db], [db, dd]])  # (2, 2, D)
    if kind == 2:
        return -np.einsum("ij,jkd,kl->ild", Kp, dK, Kp)
    if kind == 0:
        return np.zeros((2, 2, da.size))
    mean, rad, big, small = aux
    dmean = 0.5 * (da + dd)
    drad = (0.25 * (a - d) * (da - dd) + b * db) / rad
    sg = 1.0 if mean >= 0 else -1.0
    dbig, dsmall = dmean + sg * drad, dmean - sg * drad
    proj = Kp * big
    dproj = (dK - dsmall * np.eye(2)[:, :, None]) / (big - small) - proj[:, :, None] * ((dbig - dsmall) / (big - small))
    return dproj / big - Kp[:, :, None] * (dbig / big)


def _dtangent(T: np.ndarray, nrm: np.ndarray, dn: np.ndarray) -> np.ndarray:
    """Derivative ``(3, 2, D)`` of a tangent basis ``T (3, 2)`` of the normal ``nrm`` moved along ``dn (3, D)``:
    ``T(δ) = (I − n nᵀ) T`` (orthonormal to first order; every quantity here depends on the plane only)."""
    return -nrm[:, None, None] * np.einsum("kd,kb->bd", dn, T)[None]


def _dfree_basis(ct: ContactType, d, T, dd, dT, k: int) -> np.ndarray:
    """Derivative ``(6, k, D)`` of the free basis (:func:`kincontact.contact.free_basis`) along ``dd (3, D)``,
    ``dT (3, 2, D)``."""
    D = dd.shape[1]
    out = np.zeros((6, k, D))
    if ct is ContactType.ROLLING_TWIST:
        z = np.zeros(D)
        out[:3, :, :] = np.array([[z, -dd[2], dd[1]], [dd[2], z, -dd[0]], [-dd[1], dd[0], z]])
        return out
    for b in range(2):
        if ct is ContactType.ROLLING:
            out[:3, b] = (cross(dd.T, np.broadcast_to(T[:, b], (D, 3))) + cross(np.broadcast_to(d, (D, 3)), dT[:, b].T)).T
            out[3:, b] = dT[:, b]
        else:
            out[:3, b] = dT[:, b]
    return out


def rollout_numpy(data: RolloutData, idx: np.ndarray, s0: np.ndarray, kappa: np.ndarray, ds0=None, dkappa=None) -> Trajectory:
    """The numpy reference of :func:`rollout` (same arguments and results); any surface."""
    n = data.n
    Wn = len(idx)
    want = ds0 is not None
    D = ds0.shape[2] if want else 0
    res = np.empty((Wn, n, 6))
    S = np.empty((Wn, n, 3))
    Vs = np.empty((Wn, 6))
    Hfs = np.empty((Wn, n, 6, 6))
    gfs = np.empty((Wn, n, 6))
    cfs = np.empty((Wn, n))
    dS = np.empty((Wn, n, 3, D))
    dE = np.empty((Wn, n, 6, D))
    s = np.array(s0, dtype=float)
    ds = np.array(ds0, dtype=float) if want else np.zeros((n, 3, 0))
    dkap = np.array(dkappa, dtype=float) if want else np.zeros((n, 0))
    kappa = np.asarray(kappa, dtype=float)
    types = [ContactType.parse(c) for c in data.contact_types]
    cprev = dcprev = np.zeros((n, 3, D))
    first = True
    dt_prev = 0.0
    for k, j in enumerate(idx):
        S[k] = s
        dS[k] = ds
        sw = np.sqrt(data.weight[j])
        W, A, z = data.W[j] * sw[:, None, None], data.A[j] * sw[:, None, None], data.z[j] * sw[:, None]
        mk = data.mask[j]
        R = data.R[j]
        # geometry (tip coordinates) and its sensitivities
        c = np.empty((n, 3))
        nt = np.empty((n, 3))
        Sf = np.empty((n, 3, 3))
        dc = np.empty((n, 3, D))
        dnt = np.empty((n, 3, D))
        dSf = np.empty((n, 3, 3, D))
        for i, surf in enumerate(data.surfaces):
            c[i] = surf.point(s[i])
            nt[i] = surf.normal(c[i])
            Sf[i] = surf.shape_operator(c[i])
            dc[i] = surf.point_jacobian(s[i]) @ ds[i]
            dnt[i] = Sf[i] @ dc[i]
            dSf[i] = _shape_derivative(surf, s[i], c[i], dc[i], Sf[i]) if D else 0.0
        d = np.einsum("fij,fj->fi", R, c)
        nw = np.einsum("fij,fj->fi", R, nt)
        dd = np.einsum("fij,fjd->fid", R, dc)
        dnw = np.einsum("fij,fjd->fid", R, dnt)
        # per-finger projectors and the object twist
        P = np.empty((n, 6, 6))
        Bp, dB = [], []
        for i, ct in enumerate(types):
            Psi, T = free_basis_and_tangent(ct, d[i], nw[i])
            B = W[i] @ Psi
            Bpi = inv_small(B.T @ B) @ B.T
            P[i] = (EYE6 - B @ Bpi) * mk[i]
            Bp.append(Bpi)
            if D:
                dT = None if T is None else _dtangent(T, nw[i], dnw[i])
                dB.append(np.einsum("ab,bkd->akd", W[i], _dfree_basis(ct, d[i], T, dd[i], dT, Psi.shape[1])))
        PA = P @ A
        Hf = np.swapaxes(A, -1, -2) @ PA
        gf = np.einsum("fba,fb->fa", PA, z)
        H, g = Hf.sum(0), gf.sum(0)
        eps = SHIFT_RTOL * np.trace(H) / 6 + np.finfo(float).tiny
        Hp = np.linalg.inv(H + eps * EYE6)
        V = Hp @ g
        V = V + Hp @ (g - H @ V)
        q = z - np.einsum("fab,b->fa", A, V)
        e = np.einsum("fab,fb->fa", P, q)
        res[k], Vs[k], Hfs[k], gfs[k] = e, V, Hf, gf
        cfs[k] = np.einsum("fa,fab,fb->f", z, P, z)
        if D:  # exact derivative of the variable projection: dP q = -P dB w - Bp^T dB^T e
            dPq = np.empty((n, 6, D))
            for i in range(n):
                w = Bp[i] @ q[i]
                dPq[i] = -P[i] @ np.einsum("akd,k->ad", dB[i], w) - Bp[i].T @ np.einsum("akd,a->kd", dB[i], e[i])
            dV = Hp @ np.einsum("fba,fbd->ad", A, dPq)
            dE[k] = dPq - np.einsum("fab,bd->fad", PA, dV)
        if k + 1 == Wn:
            break
        dt = data.t[idx[k + 1]] - data.t[j]
        # relative twist object - tip at the contacts, tip axes
        cen, p, tw = data.centroid[j], data.p[j], data.twists[j]
        wo, vo = V[3:], V[:3]
        wf = tw[:, 3:]
        w_rel = np.einsum("fji,fj->fi", R, wo[None] - wf)
        v_w = vo[None] + cross(np.broadcast_to(wo, (n, 3)), p + d - cen) - tw[:, :3] - cross(wf, d)
        v_rel = np.einsum("fji,fj->fi", R, v_w) * data.sliding[:, None]
        cdot = np.empty((n, 3))
        dcdot = np.empty((n, 3, D))
        for i in range(n):
            ni = nt[i]
            Pt = EYE3 - np.outer(ni, ni)
            M = Sf[i] + kappa[i] * Pt
            T2 = tangent_basis(ni)
            Kq = T2.T @ M @ T2
            a, b, dk = Kq[0, 0], 0.5 * (Kq[0, 1] + Kq[1, 0]), Kq[1, 1]
            kind, Kp, aux = _pinv2(a, b, dk, CURVATURE_RCOND)
            rhs = np.cross(w_rel[i], ni) + kappa[i] * (Pt @ v_rel[i])
            Minv = T2 @ Kp @ T2.T
            cdot[i] = Minv @ rhs
            if not D:
                continue
            dV_w = np.einsum("ji,jd->id", R[i], dV[3:])
            arm = np.broadcast_to(p[i] + d[i] - cen, (D, 3))
            dv_w = dV[:3] + cross(dV[3:].T, arm).T + cross(np.broadcast_to(wo - wf[i], (D, 3)), dd[i].T).T
            dv_rel = np.einsum("ji,jd->id", R[i], dv_w) * data.sliding[i]
            dn = dnt[i]
            dPt = -(dn[:, None, :] * ni[None, :, None] + ni[:, None, None] * dn[None, :, :])
            drhs = (cross(dV_w.T, np.broadcast_to(ni, (D, 3))) + cross(np.broadcast_to(w_rel[i], (D, 3)), dn.T)).T
            drhs += np.outer(Pt @ v_rel[i], dkap[i]) + kappa[i] * (np.einsum("abd,b->ad", dPt, v_rel[i]) + Pt @ dv_rel)
            dM = dSf[i] + Pt[:, :, None] * dkap[i] + kappa[i] * dPt
            dT2 = _dtangent(T2, ni, dn)
            dKq = np.einsum("kad,kl,lb->abd", dT2, M, T2) + np.einsum("ka,kld,lb->abd", T2, dM, T2)
            dKq += np.einsum("ka,kl,lbd->abd", T2, M, dT2)
            dKp = _dpinv2(kind, Kp, aux, a, b, dk, dKq[0, 0], 0.5 * (dKq[0, 1] + dKq[1, 0]), dKq[1, 1])
            y = T2.T @ rhs
            dcdot[i] = (
                np.einsum("abd,b->ad", dT2, Kp @ y)
                + T2 @ np.einsum("abd,b->ad", dKp, y)
                + T2 @ Kp @ np.einsum("kbd,k->bd", dT2, rhs)
                + Minv @ drhs
            )
        rate, drate = cdot, dcdot
        if not first:
            bb = 0.5 * dt / dt_prev
            rate = (1.0 + bb) * cdot - bb * cprev
            drate = (1.0 + bb) * dcdot - bb * dcprev
        x = c + rate * dt
        xn = np.sqrt(np.sum(x * x, axis=-1))
        s = x / xn[:, None]
        if D:
            dx = dc + drate * dt
            ds = (dx - s[:, :, None] * np.einsum("fk,fkd->fd", s, dx)[:, None, :]) / xn[:, None, None]
        cprev, dcprev, dt_prev, first = cdot, dcdot, dt, False
    return Trajectory(res, S, Vs, Hfs, gfs, cfs, dS if want else None, dE if want else None)


# ---- the compiled kernel ----------------------------------------------------------------------------------
# fixed dtypes and layouts (float64 / int64, C-contiguous) so that it compiles once; cached on disk. Small
# helpers are inlined (a compiled call with array arguments costs reference counting per argument).
_jit = njit(cache=True, error_model="numpy")
_inl = njit(cache=True, error_model="numpy", inline="always")


@_inl
def _k_grad_hess(kind, par, p, g, Hs):
    """Gradient ``g (3,)`` and Hessian ``Hs (3, 3)`` of the built-in implicit function at ``p`` (as :mod:`kincontact.surfaces`)."""
    if kind == SURF_SPHERE:
        r = np.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
        for a in range(3):
            g[a] = p[a] / r
        for a in range(3):
            for b in range(3):
                Hs[a, b] = ((1.0 if a == b else 0.0) - g[a] * g[b]) / r
    elif kind == SURF_ELLIPSOID:
        y0, y1, y2 = p[0] / par[0], p[1] / par[1], p[2] / par[2]
        ry = np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
        u0, u1, u2 = y0 / ry, y1 / ry, y2 / ry
        g[0], g[1], g[2] = u0 / par[0], u1 / par[1], u2 / par[2]
        u = (u0, u1, u2)
        for a in range(3):
            for b in range(3):
                Hs[a, b] = ((1.0 if a == b else 0.0) - u[a] * u[b]) / ry / par[a] / par[b]
    else:  # capsule
        hl = par[1]
        qz = min(max(p[2], -hl), hl)
        g0, g1, g2 = p[0], p[1], p[2] - qz
        gg = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        g[0], g[1], g[2] = g0 / gg, g1 / gg, g2 / gg
        for a in range(3):
            for b in range(3):
                Hs[a, b] = (1.0 if a == b else 0.0) - g[a] * g[b]
        if abs(p[2]) < hl:
            Hs[2, 2] -= 1.0
        for a in range(3):
            for b in range(3):
                Hs[a, b] /= gg


@_inl
def _k_geometry(kind, par, s, c, nt, Jp, Sf, g, Hs, ndir, ds, dc, dnt, dSf, wk):
    """Contact point ``c``, normal ``nt``, point Jacobian ``Jp``, shape operator ``Sf`` of a built-in surface at
    the ray direction ``s`` (tip coordinates), and along the ``ndir`` ray steps ``ds (3, D)`` their derivatives
    ``dc, dnt (3, D)``, ``dSf (3, 3, D)``. ``g (3,)``, ``Hs (3, 3)``, ``wk (5, 3, 3)`` scratch (no allocation per call)."""
    if kind == SURF_SPHERE:
        rho = par[0]
    elif kind == SURF_ELLIPSOID:
        y0, y1, y2 = s[0] / par[0], s[1] / par[1], s[2] / par[2]
        rho = 1.0 / np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    else:
        rad, hl = par[0], par[1]
        sxy = np.hypot(s[0], s[1])
        rho_cyl = rad / max(sxy, 1e-12) if sxy > 1e-12 else np.inf
        sgn = 1.0 if s[2] > 0 else (-1.0 if s[2] < 0 else 0.0)
        sc = s[2] * sgn * hl
        rho_cap = sc + np.sqrt(max(sc * sc - hl * hl + rad * rad, 0.0))
        rho = rho_cyl if abs(rho_cyl * s[2]) <= hl else rho_cap
    for a in range(3):
        c[a] = rho * s[a]
    _k_grad_hess(kind, par, c, g, Hs)
    gn = np.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    for a in range(3):
        nt[a] = g[a] / gn
    gs = g[0] * s[0] + g[1] * s[1] + g[2] * s[2]
    for a in range(3):
        for b in range(3):
            Jp[a, b] = rho * ((1.0 if a == b else 0.0) - s[a] * g[b] / gs)
    P = wk[0]
    for a in range(3):
        for b in range(3):
            P[a, b] = (1.0 if a == b else 0.0) - nt[a] * nt[b]
    if kind == SURF_SPHERE:
        for a in range(3):
            for b in range(3):
                Sf[a, b] = P[a, b] / rho
    else:
        HP = wk[1]
        for a in range(3):
            for b in range(3):
                HP[a, b] = Hs[a, 0] * P[0, b] + Hs[a, 1] * P[1, b] + Hs[a, 2] * P[2, b]
        for a in range(3):
            for b in range(3):
                Sf[a, b] = (P[a, 0] * HP[0, b] + P[a, 1] * HP[1, b] + P[a, 2] * HP[2, b]) / gn
    if ndir == 0:
        return
    dH = wk[2]
    dP = wk[3]
    dp = wk[4, 0]
    dn = wk[4, 1]
    du = wk[4, 2]
    # the loops over the directions innermost (contiguous in memory)
    for a in range(3):
        j0, j1, j2 = Jp[a, 0], Jp[a, 1], Jp[a, 2]
        for d in range(ndir):
            dc[a, d] = j0 * ds[0, d] + j1 * ds[1, d] + j2 * ds[2, d]
    for a in range(3):
        s0, s1, s2 = Sf[a, 0], Sf[a, 1], Sf[a, 2]
        for d in range(ndir):
            dnt[a, d] = s0 * dc[0, d] + s1 * dc[1, d] + s2 * dc[2, d]
    if kind == SURF_SPHERE:  # S = (I - n n^T) / r, n = p / r
        r2 = rho * rho
        for a in range(3):
            for b in range(3):
                na, nb = nt[a], nt[b]
                for d in range(ndir):
                    dSf[a, b, d] = -(dc[a, d] * nb + na * dc[b, d]) / r2
        return
    for d in range(ndir):
        for a in range(3):
            dp[a] = dc[a, d]
        # S = P Hs P / |g|: dS = (dP Hs P + P dHs P + P Hs dP) / |g| - S d|g| / |g|
        if kind == SURF_ELLIPSOID:
            y0, y1, y2 = c[0] / par[0], c[1] / par[1], c[2] / par[2]
            ry = np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
            u0, u1, u2 = y0 / ry, y1 / ry, y2 / ry
            dy0, dy1, dy2 = dp[0] / par[0], dp[1] / par[1], dp[2] / par[2]
            dry = u0 * dy0 + u1 * dy1 + u2 * dy2
            du[0], du[1], du[2] = (dy0 - u0 * dry) / ry, (dy1 - u1 * dry) / ry, (dy2 - u2 * dry) / ry
            u = (u0, u1, u2)
            for a in range(3):
                for b in range(3):
                    base = (1.0 if a == b else 0.0) - u[a] * u[b]
                    dH[a, b] = (-(du[a] * u[b] + u[a] * du[b]) / ry - base * dry / (ry * ry)) / par[a] / par[b]
        else:
            hl = par[1]
            qz = min(max(c[2], -hl), hl)
            g0, g1, g2 = c[0], c[1], c[2] - qz
            gg = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            u0, u1, u2 = g0 / gg, g1 / gg, g2 / gg
            dg2 = 0.0 if abs(c[2]) < hl else dp[2]
            dgg = u0 * dp[0] + u1 * dp[1] + u2 * dg2
            du[0], du[1], du[2] = (dp[0] - u0 * dgg) / gg, (dp[1] - u1 * dgg) / gg, (dg2 - u2 * dgg) / gg
            u = (u0, u1, u2)
            for a in range(3):
                for b in range(3):
                    dH[a, b] = -(du[a] * u[b] + u[a] * du[b]) / gg - Hs[a, b] * dgg / gg
        dgn = 0.0
        for a in range(3):
            acc = Hs[a, 0] * dp[0] + Hs[a, 1] * dp[1] + Hs[a, 2] * dp[2]  # d(grad)
            du[a] = acc
            dgn += nt[a] * acc
        for a in range(3):
            dn[a] = (du[a] - nt[a] * dgn) / gn
        for a in range(3):
            for b in range(3):
                dP[a, b] = -(dn[a] * nt[b] + nt[a] * dn[b])
        # T1 = dP Hs P + P Hs dP (symmetric pair), T2 = P dH P
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for q in range(3):
                    for r in range(3):
                        acc += dP[a, q] * Hs[q, r] * P[r, b] + P[a, q] * dH[q, r] * P[r, b] + P[a, q] * Hs[q, r] * dP[r, b]
                dSf[a, b, d] = acc / gn - Sf[a, b] * dgn / gn


@_inl
def _k_inv6(H, eps, out, work):
    """``out = (H + eps I)^-1`` for a 6x6 ``H`` by Gauss–Jordan with partial pivoting (``work (6, 12)``)."""
    for a in range(6):
        for b in range(6):
            work[a, b] = H[a, b] + (eps if a == b else 0.0)
            work[a, 6 + b] = 1.0 if a == b else 0.0
    for col in range(6):
        piv = col
        best = abs(work[col, col])
        for r in range(col + 1, 6):
            if abs(work[r, col]) > best:
                best = abs(work[r, col])
                piv = r
        if piv != col:
            for b in range(12):
                tmp = work[col, b]
                work[col, b] = work[piv, b]
                work[piv, b] = tmp
        inv = 1.0 / work[col, col]
        for b in range(12):
            work[col, b] *= inv
        for r in range(6):
            if r != col:
                f = work[r, col]
                if f != 0.0:
                    for b in range(12):
                        work[r, b] -= f * work[col, b]
    for a in range(6):
        for b in range(6):
            out[a, b] = work[a, 6 + b]


@_jit
def rollout_kernel(
    t, R, p, centroid, A, W, z, twists, mask, weight, ctype, skind, spar, sliding, idx, s0, kappa, ds0, dkappa, rcond, shift_rtol
):
    """Compiled :func:`rollout_numpy` for built-in surfaces: the arrays of :class:`RolloutData`, contact codes
    ``ctype``, surface codes ``skind, spar`` (:func:`kincontact.kernels.scene_codes`), sample indices ``idx (Wn,)``,
    start ``s0 (n, 3)``, ``kappa (n,)``, sensitivities ``ds0 (n, 3, D)``, ``dkappa (n, D)`` (``D = 0``: none).
    Returns ``(residual, s, V, Hf, gf, cf, ds, dresidual)`` as :class:`Trajectory`."""
    n = s0.shape[0]
    D = ds0.shape[2]
    Wn = idx.shape[0]
    res = np.empty((Wn, n, 6))
    S = np.empty((Wn, n, 3))
    Vo = np.empty((Wn, 6))
    Hfo = np.empty((Wn, n, 6, 6))
    gfo = np.empty((Wn, n, 6))
    cfo = np.empty((Wn, n))
    dSo = np.empty((Wn, n, 3, D))
    dEo = np.empty((Wn, n, 6, D))
    s = s0.copy()
    ds = ds0.copy()
    # per-sample scratch
    Wj = np.empty((n, 6, 6))
    Aj = np.empty((n, 6, 6))
    zj = np.empty((n, 6))
    c = np.empty((n, 3))
    nt = np.empty((n, 3))
    Jp = np.empty((n, 3, 3))
    Sf = np.empty((n, 3, 3))
    dc = np.zeros((n, 3, D))
    dnt = np.zeros((n, 3, D))
    dSf = np.zeros((n, 3, 3, D))
    g3 = np.empty(3)
    gwk = np.empty((5, 3, 3))
    H3 = np.empty((3, 3))
    dw = np.empty((n, 3))
    nw = np.empty((n, 3))
    ddw = np.empty((n, 3, D))
    dnw = np.empty((n, 3, D))
    T = np.zeros((n, 3, 2))
    Psi = np.zeros((6, 3))
    B = np.zeros((n, 6, 3))
    Bp = np.zeros((n, 3, 6))
    M = np.zeros((3, 3))
    Mi = np.zeros((3, 3))
    P = np.empty((n, 6, 6))
    PA = np.empty((n, 6, 6))
    H = np.empty((6, 6))
    g = np.empty(6)
    Hp = np.empty((6, 6))
    work = np.empty((6, 12))
    V = np.empty(6)
    tmp = np.empty(6)
    q = np.empty((n, 6))
    e = np.empty((n, 6))
    wv = np.zeros((n, 3))
    hv = np.empty(6)
    Mg = np.zeros((6, 6))
    Um = np.zeros((3, 6))
    Gm = np.zeros((6, 6))
    Km = np.zeros((6, 6))
    AK = np.zeros((6, 6))
    dPq = np.empty((n, 6, D))
    acc6 = np.empty((6, D))
    dV = np.empty((6, D))
    kf = np.empty(n, dtype=np.int64)
    for i in range(n):
        kf[i] = 3 if ctype[i] == CT_ROLLING_TWIST else 2
    cdot = np.zeros((n, 3))
    dcdot = np.zeros((n, 3, D))
    cprev = np.zeros((n, 3))
    dcprev = np.zeros((n, 3, D))
    dt_prev = 0.0
    T2 = np.empty((3, 2))
    Mc = np.empty((3, 3))
    Pt = np.empty((3, 3))
    wr = np.empty(3)
    vr = np.empty(3)
    rhs = np.empty(3)
    nMT = np.empty(2)
    TMn = np.empty(2)
    nT = np.empty(2)
    TPT = np.empty((2, 2))
    Kp = np.empty((2, 2))
    y = np.empty(2)
    for k in range(Wn):
        j = idx[k]
        for i in range(n):
            for a in range(3):
                S[k, i, a] = s[i, a]
                for d in range(D):
                    dSo[k, i, a, d] = ds[i, a, d]
        for i in range(n):
            sw = np.sqrt(weight[j, i])
            for a in range(6):
                zj[i, a] = z[j, i, a] * sw
                for b in range(6):
                    Wj[i, a, b] = W[j, i, a, b] * sw
                    Aj[i, a, b] = A[j, i, a, b] * sw
        # geometry (tip coordinates), world contact and normal, with sensitivities
        for i in range(n):
            _k_geometry(skind[i], spar[i], s[i], c[i], nt[i], Jp[i], Sf[i], g3, H3, D, ds[i], dc[i], dnt[i], dSf[i], gwk)
            Rm = R[j, i]
            for a in range(3):
                dw[i, a] = Rm[a, 0] * c[i, 0] + Rm[a, 1] * c[i, 1] + Rm[a, 2] * c[i, 2]
                nw[i, a] = Rm[a, 0] * nt[i, 0] + Rm[a, 1] * nt[i, 1] + Rm[a, 2] * nt[i, 2]
                for d in range(D):
                    ddw[i, a, d] = Rm[a, 0] * dc[i, 0, d] + Rm[a, 1] * dc[i, 1, d] + Rm[a, 2] * dc[i, 2, d]
                    dnw[i, a, d] = Rm[a, 0] * dnt[i, 0, d] + Rm[a, 1] * dnt[i, 1, d] + Rm[a, 2] * dnt[i, 2, d]
        # per-finger free basis, least-squares operator and projector
        for a in range(6):
            g[a] = 0.0
            for b in range(6):
                H[a, b] = 0.0
        for i in range(n):
            ct = ctype[i]
            kk = kf[i]
            di = dw[i]
            for a in range(6):
                for b in range(3):
                    Psi[a, b] = 0.0
            if ct == CT_ROLLING_TWIST:
                Psi[0, 1], Psi[0, 2] = -di[2], di[1]
                Psi[1, 0], Psi[1, 2] = di[2], -di[0]
                Psi[2, 0], Psi[2, 1] = -di[1], di[0]
                Psi[3, 0] = Psi[4, 1] = Psi[5, 2] = 1.0
            else:
                tangent_basis_kernel(nw[i], T[i])
                for b in range(2):
                    t0, t1, t2 = T[i, 0, b], T[i, 1, b], T[i, 2, b]
                    if ct == CT_ROLLING:
                        Psi[0, b] = di[1] * t2 - di[2] * t1
                        Psi[1, b] = di[2] * t0 - di[0] * t2
                        Psi[2, b] = di[0] * t1 - di[1] * t0
                        Psi[3, b], Psi[4, b], Psi[5, b] = t0, t1, t2
                    else:
                        Psi[0, b], Psi[1, b], Psi[2, b] = t0, t1, t2
            for a in range(6):
                for b in range(kk):
                    acc = 0.0
                    for r in range(6):
                        acc += Wj[i, a, r] * Psi[r, b]
                    B[i, a, b] = acc
            for a in range(kk):
                for b in range(kk):
                    acc = 0.0
                    for r in range(6):
                        acc += B[i, r, a] * B[i, r, b]
                    M[a, b] = acc
            if kk == 2:
                det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
                Mi[0, 0], Mi[0, 1] = M[1, 1] / det, -M[0, 1] / det
                Mi[1, 0], Mi[1, 1] = -M[1, 0] / det, M[0, 0] / det
            else:
                for col in range(3):
                    r1, r2 = (col + 1) % 3, (col + 2) % 3
                    Mi[0, col] = M[r1, 1] * M[r2, 2] - M[r1, 2] * M[r2, 1]
                    Mi[1, col] = M[r1, 2] * M[r2, 0] - M[r1, 0] * M[r2, 2]
                    Mi[2, col] = M[r1, 0] * M[r2, 1] - M[r1, 1] * M[r2, 0]
                det = M[0, 0] * Mi[0, 0] + M[0, 1] * Mi[1, 0] + M[0, 2] * Mi[2, 0]
                for a in range(3):
                    for b in range(3):
                        Mi[a, b] /= det
            for a in range(kk):
                for b in range(6):
                    acc = 0.0
                    for r in range(kk):
                        acc += Mi[a, r] * B[i, b, r]
                    Bp[i, a, b] = acc
            mk = mask[j, i]
            for a in range(6):
                for b in range(6):
                    acc = 1.0 if a == b else 0.0
                    for r in range(kk):
                        acc -= B[i, a, r] * Bp[i, r, b]
                    P[i, a, b] = acc * mk
            for a in range(6):
                for b in range(6):
                    acc = 0.0
                    for r in range(6):
                        acc += P[i, a, r] * Aj[i, r, b]
                    PA[i, a, b] = acc
            Hfk = Hfo[k, i]
            for a in range(6):
                for b in range(6):
                    acc = 0.0
                    for r in range(6):
                        acc += Aj[i, r, a] * PA[i, r, b]
                    Hfk[a, b] = acc
                    H[a, b] += acc
            cfv = 0.0
            for a in range(6):
                acc = 0.0
                acc2 = 0.0
                for r in range(6):
                    acc += PA[i, r, a] * zj[i, r]
                    acc2 += P[i, a, r] * zj[i, r]
                gfo[k, i, a] = acc
                g[a] += acc
                cfv += zj[i, a] * acc2
            cfo[k, i] = cfv
        # object twist: shifted inverse with one refinement step (as measure.evaluate)
        tr = 0.0
        for a in range(6):
            tr += H[a, a]
        _k_inv6(H, shift_rtol * tr / 6.0 + _TINY, Hp, work)
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc += Hp[a, b] * g[b]
            V[a] = acc
        for a in range(6):
            acc = g[a]
            for b in range(6):
                acc -= H[a, b] * V[b]
            tmp[a] = acc
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc += Hp[a, b] * tmp[b]
            V[a] += acc
            Vo[k, a] = V[a]
        for i in range(n):
            for a in range(6):
                acc = zj[i, a]
                for b in range(6):
                    acc -= Aj[i, a, b] * V[b]
                q[i, a] = acc
            for a in range(6):
                acc = 0.0
                for b in range(6):
                    acc += P[i, a, b] * q[i, b]
                e[i, a] = acc
                res[k, i, a] = acc
            for a in range(kf[i]):
                acc = 0.0
                for b in range(6):
                    acc += Bp[i, a, b] * q[i, b]
                wv[i, a] = acc
        if D:  # exact variable-projection derivative: dP q = -P dB w - Bp^T dB^T e; dV = Hp sum A^T dP q
            # dB = W dPsi is linear in x = (dd, dn) (the world contact's and normal's derivatives): per finger
            # dB w = W Mg x and dB^T e = U x with Mg (6, 6), U (k, 6) from the free basis's form, so that
            # dP q = -K x with K = P W Mg + Bp^T U, built once per sample (kincontact.contact.free_basis)
            for a in range(6):
                for d in range(D):
                    acc6[a, d] = 0.0
            for i in range(n):
                ct = ctype[i]
                kk = kf[i]
                di = dw[i]
                ni = nw[i]
                for a in range(6):
                    acc = 0.0
                    for r in range(6):
                        acc += Wj[i, r, a] * e[i, r]
                    hv[a] = acc  # W^T e
                for a in range(6):
                    for b in range(6):
                        Mg[a, b] = 0.0
                    for b in range(3):
                        Um[b, a] = 0.0
                if ct == CT_ROLLING_TWIST:  # dPsi[:3, b] = dd x e_b: dPsi w = -[w]x dd, h . dPsi[:, b] = (e_b x h) . dd
                    w0, w1, w2 = wv[i, 0], wv[i, 1], wv[i, 2]
                    Mg[0, 1], Mg[0, 2] = w2, -w1
                    Mg[1, 0], Mg[1, 2] = -w2, w0
                    Mg[2, 0], Mg[2, 1] = w1, -w0
                    h0, h1, h2 = hv[0], hv[1], hv[2]
                    Um[0, 1], Um[0, 2] = -h2, h1
                    Um[1, 0], Um[1, 2] = h2, -h0
                    Um[2, 0], Um[2, 1] = -h1, h0
                    c0, c1, nr = 0, 3, 3
                else:  # dT_b = -n (T_b . dn); rolling: dPsi[:, b] = (dd x T_b + d x dT_b, dT_b); sliding: (dT_b, 0)
                    tw0 = wv[i, 0] * T[i, 0, 0] + wv[i, 1] * T[i, 0, 1]
                    tw1 = wv[i, 0] * T[i, 1, 0] + wv[i, 1] * T[i, 1, 1]
                    tw2 = wv[i, 0] * T[i, 2, 0] + wv[i, 1] * T[i, 2, 1]
                    tw = (tw0, tw1, tw2)
                    if ct == CT_ROLLING:
                        dn0 = di[1] * ni[2] - di[2] * ni[1]
                        dn1 = di[2] * ni[0] - di[0] * ni[2]
                        dn2 = di[0] * ni[1] - di[1] * ni[0]
                        dxn = (dn0, dn1, dn2)
                        Mg[0, 1], Mg[0, 2] = tw2, -tw1  # dd x Tw = -[Tw]x dd
                        Mg[1, 0], Mg[1, 2] = -tw2, tw0
                        Mg[2, 0], Mg[2, 1] = tw1, -tw0
                        for a in range(3):
                            for b in range(3):
                                Mg[a, 3 + b] = -dxn[a] * tw[b]
                                Mg[3 + a, 3 + b] = -ni[a] * tw[b]
                        cc = (hv[0] * dn0 + hv[1] * dn1 + hv[2] * dn2) + (hv[3] * ni[0] + hv[4] * ni[1] + hv[5] * ni[2])
                        for b in range(2):
                            t0, t1, t2 = T[i, 0, b], T[i, 1, b], T[i, 2, b]
                            Um[b, 0] = t1 * hv[2] - t2 * hv[1]  # (T_b x h) . dd
                            Um[b, 1] = t2 * hv[0] - t0 * hv[2]
                            Um[b, 2] = t0 * hv[1] - t1 * hv[0]
                            Um[b, 3], Um[b, 4], Um[b, 5] = -cc * t0, -cc * t1, -cc * t2
                        c0, c1, nr = 0, 6, 6
                    else:
                        for a in range(3):
                            for b in range(3):
                                Mg[a, 3 + b] = -ni[a] * tw[b]
                        cc = hv[0] * ni[0] + hv[1] * ni[1] + hv[2] * ni[2]
                        for b in range(2):
                            Um[b, 3], Um[b, 4], Um[b, 5] = -cc * T[i, 0, b], -cc * T[i, 1, b], -cc * T[i, 2, b]
                        c0, c1, nr = 3, 6, 3
                for a in range(6):  # G = W Mg (rows of Mg below nr are zero)
                    for b in range(c0, c1):
                        acc = 0.0
                        for r in range(nr):
                            acc += Wj[i, a, r] * Mg[r, b]
                        Gm[a, b] = acc
                for a in range(6):  # K = P G + Bp^T U
                    for b in range(c0, c1):
                        acc = 0.0
                        for r in range(6):
                            acc += P[i, a, r] * Gm[r, b]
                        for r in range(kk):
                            acc += Bp[i, r, a] * Um[r, b]
                        Km[a, b] = acc
                for a in range(6):  # A^T K: the finger's part of the object twist's derivative
                    for b in range(c0, c1):
                        acc = 0.0
                        for r in range(6):
                            acc += Aj[i, r, a] * Km[r, b]
                        AK[a, b] = acc
                for d in range(D):
                    x0, x1, x2 = ddw[i, 0, d], ddw[i, 1, d], ddw[i, 2, d]
                    x3, x4, x5 = dnw[i, 0, d], dnw[i, 1, d], dnw[i, 2, d]
                    for a in range(6):
                        if c1 == 3:  # rolling with twist: the contact's derivative only
                            acc = -(Km[a, 0] * x0 + Km[a, 1] * x1 + Km[a, 2] * x2)
                            acc2 = -(AK[a, 0] * x0 + AK[a, 1] * x1 + AK[a, 2] * x2)
                        elif c0 == 3:  # sliding: the normal's only
                            acc = -(Km[a, 3] * x3 + Km[a, 4] * x4 + Km[a, 5] * x5)
                            acc2 = -(AK[a, 3] * x3 + AK[a, 4] * x4 + AK[a, 5] * x5)
                        else:
                            acc = -(Km[a, 0] * x0 + Km[a, 1] * x1 + Km[a, 2] * x2 + Km[a, 3] * x3 + Km[a, 4] * x4 + Km[a, 5] * x5)
                            acc2 = -(AK[a, 0] * x0 + AK[a, 1] * x1 + AK[a, 2] * x2 + AK[a, 3] * x3 + AK[a, 4] * x4 + AK[a, 5] * x5)
                        dPq[i, a, d] = acc
                        acc6[a, d] += acc2
            for a in range(6):
                for d in range(D):
                    acc = 0.0
                    for b in range(6):
                        acc += Hp[a, b] * acc6[b, d]
                    dV[a, d] = acc
            for i in range(n):
                for a in range(6):
                    for d in range(D):
                        acc = dPq[i, a, d]
                        for b in range(6):
                            acc -= PA[i, a, b] * dV[b, d]
                        dEo[k, i, a, d] = acc
        if k + 1 == Wn:
            break
        dt = t[idx[k + 1]] - t[j]
        cen = centroid[j]
        wo0, wo1, wo2 = V[3], V[4], V[5]
        for i in range(n):
            Rm = R[j, i]
            tw = twists[j, i]
            di = dw[i]
            ni = nt[i]
            kap = kappa[i]
            sl = sliding[i]
            # relative twist object - tip at the contact (world), then tip axes
            xw0 = p[j, i, 0] + di[0] - cen[0]
            xw1 = p[j, i, 1] + di[1] - cen[1]
            xw2 = p[j, i, 2] + di[2] - cen[2]
            om0, om1, om2 = wo0 - tw[3], wo1 - tw[4], wo2 - tw[5]
            vw0 = V[0] + (wo1 * xw2 - wo2 * xw1) - tw[0] - (tw[4] * di[2] - tw[5] * di[1])
            vw1 = V[1] + (wo2 * xw0 - wo0 * xw2) - tw[1] - (tw[5] * di[0] - tw[3] * di[2])
            vw2 = V[2] + (wo0 * xw1 - wo1 * xw0) - tw[2] - (tw[3] * di[1] - tw[4] * di[0])
            for a in range(3):
                wr[a] = Rm[0, a] * om0 + Rm[1, a] * om1 + Rm[2, a] * om2
                vr[a] = (Rm[0, a] * vw0 + Rm[1, a] * vw1 + Rm[2, a] * vw2) * sl
            for a in range(3):
                for b in range(3):
                    Pt[a, b] = (1.0 if a == b else 0.0) - ni[a] * ni[b]
                    Mc[a, b] = Sf[i, a, b] + kap * Pt[a, b]
            tangent_basis_kernel(ni, T2)
            ka = kb = kd = 0.0
            for r in range(3):
                for q2 in range(3):
                    ka += T2[r, 0] * Mc[r, q2] * T2[q2, 0]
                    kb += 0.5 * (T2[r, 0] * Mc[r, q2] * T2[q2, 1] + T2[r, 1] * Mc[r, q2] * T2[q2, 0])
                    kd += T2[r, 1] * Mc[r, q2] * T2[q2, 1]
            mean = 0.5 * (ka + kd)
            rad = np.hypot(0.5 * (ka - kd), kb)
            sg = 1.0 if mean >= 0 else -1.0
            big, small = mean + sg * rad, mean - sg * rad
            if abs(small) > rcond * abs(big):
                kind2 = 2
                det = ka * kd - kb * kb
                Kp[0, 0], Kp[0, 1], Kp[1, 0], Kp[1, 1] = kd / det, -kb / det, -kb / det, ka / det
            elif abs(big) > 0:
                kind2 = 1
                Kp[0, 0] = (ka - small) / (big - small) / big
                Kp[0, 1] = kb / (big - small) / big
                Kp[1, 0] = Kp[0, 1]
                Kp[1, 1] = (kd - small) / (big - small) / big
            else:
                kind2 = 0
                Kp[0, 0] = Kp[0, 1] = Kp[1, 0] = Kp[1, 1] = 0.0
            pv0 = Pt[0, 0] * vr[0] + Pt[0, 1] * vr[1] + Pt[0, 2] * vr[2]
            pv1 = Pt[1, 0] * vr[0] + Pt[1, 1] * vr[1] + Pt[1, 2] * vr[2]
            pv2 = Pt[2, 0] * vr[0] + Pt[2, 1] * vr[1] + Pt[2, 2] * vr[2]
            rhs[0] = wr[1] * ni[2] - wr[2] * ni[1] + kap * pv0
            rhs[1] = wr[2] * ni[0] - wr[0] * ni[2] + kap * pv1
            rhs[2] = wr[0] * ni[1] - wr[1] * ni[0] + kap * pv2
            y[0] = T2[0, 0] * rhs[0] + T2[1, 0] * rhs[1] + T2[2, 0] * rhs[2]
            y[1] = T2[0, 1] * rhs[0] + T2[1, 1] * rhs[1] + T2[2, 1] * rhs[2]
            ky0 = Kp[0, 0] * y[0] + Kp[0, 1] * y[1]
            ky1 = Kp[1, 0] * y[0] + Kp[1, 1] * y[1]
            for a in range(3):
                cdot[i, a] = T2[a, 0] * ky0 + T2[a, 1] * ky1
            # d-independent parts of dKq = dT2^T M T2 + T2^T dM T2 + T2^T M dT2 with dT2 = -n (dn^T T2) and
            # dM = dS + dk Pt - kap (dn n^T + n dn^T): n^T M T2, T2^T M n, T2^T Pt T2 and n^T T2 (zero in exact
            # arithmetic, kept: the sums are the full ones)
            for b in range(2):
                acc = 0.0
                acc2 = 0.0
                for r in range(3):
                    acc += ni[r] * (Mc[r, 0] * T2[0, b] + Mc[r, 1] * T2[1, b] + Mc[r, 2] * T2[2, b])
                    acc2 += (T2[0, b] * Mc[0, r] + T2[1, b] * Mc[1, r] + T2[2, b] * Mc[2, r]) * ni[r]
                nMT[b] = acc
                TMn[b] = acc2
                nT[b] = ni[0] * T2[0, b] + ni[1] * T2[1, b] + ni[2] * T2[2, b]
                for c2 in range(2):
                    acc = 0.0
                    for r in range(3):
                        acc += T2[r, b] * (Pt[r, 0] * T2[0, c2] + Pt[r, 1] * T2[1, c2] + Pt[r, 2] * T2[2, c2])
                    TPT[b, c2] = acc
            nrhs = ni[0] * rhs[0] + ni[1] * rhs[1] + ni[2] * rhs[2]
            ndv = ni[0] * vr[0] + ni[1] * vr[1] + ni[2] * vr[2]
            for d in range(D):
                dn0, dn1, dn2 = dnt[i, 0, d], dnt[i, 1, d], dnt[i, 2, d]
                # relative twist's derivative (world), then tip axes
                dvw0 = dV[0, d] + (dV[4, d] * xw2 - dV[5, d] * xw1) + (om1 * ddw[i, 2, d] - om2 * ddw[i, 1, d])
                dvw1 = dV[1, d] + (dV[5, d] * xw0 - dV[3, d] * xw2) + (om2 * ddw[i, 0, d] - om0 * ddw[i, 2, d])
                dvw2 = dV[2, d] + (dV[3, d] * xw1 - dV[4, d] * xw0) + (om0 * ddw[i, 1, d] - om1 * ddw[i, 0, d])
                dwr0 = Rm[0, 0] * dV[3, d] + Rm[1, 0] * dV[4, d] + Rm[2, 0] * dV[5, d]
                dwr1 = Rm[0, 1] * dV[3, d] + Rm[1, 1] * dV[4, d] + Rm[2, 1] * dV[5, d]
                dwr2 = Rm[0, 2] * dV[3, d] + Rm[1, 2] * dV[4, d] + Rm[2, 2] * dV[5, d]
                dvr0 = (Rm[0, 0] * dvw0 + Rm[1, 0] * dvw1 + Rm[2, 0] * dvw2) * sl
                dvr1 = (Rm[0, 1] * dvw0 + Rm[1, 1] * dvw1 + Rm[2, 1] * dvw2) * sl
                dvr2 = (Rm[0, 2] * dvw0 + Rm[1, 2] * dvw1 + Rm[2, 2] * dvw2) * sl
                dk = dkappa[i, d]
                dnv = dn0 * vr[0] + dn1 * vr[1] + dn2 * vr[2]
                ndvr = ni[0] * dvr0 + ni[1] * dvr1 + ni[2] * dvr2
                # d(Pt v) = dPt v + Pt dv, dPt = -(dn n^T + n dn^T)
                dpv0 = -(dn0 * ndv + ni[0] * dnv) + dvr0 - ni[0] * ndvr
                dpv1 = -(dn1 * ndv + ni[1] * dnv) + dvr1 - ni[1] * ndvr
                dpv2 = -(dn2 * ndv + ni[2] * dnv) + dvr2 - ni[2] * ndvr
                dr0 = (dwr1 * ni[2] - dwr2 * ni[1]) + (wr[1] * dn2 - wr[2] * dn1) + dk * pv0 + kap * dpv0
                dr1 = (dwr2 * ni[0] - dwr0 * ni[2]) + (wr[2] * dn0 - wr[0] * dn2) + dk * pv1 + kap * dpv1
                dr2 = (dwr0 * ni[1] - dwr1 * ni[0]) + (wr[0] * dn1 - wr[1] * dn0) + dk * pv2 + kap * dpv2
                # dT2[:, b] = -n (dn . T2[:, b])
                dot0 = dn0 * T2[0, 0] + dn1 * T2[1, 0] + dn2 * T2[2, 0]
                dot1 = dn0 * T2[0, 1] + dn1 * T2[1, 1] + dn2 * T2[2, 1]
                # T2^T dS T2
                x00 = dSf[i, 0, 0, d] * T2[0, 0] + dSf[i, 0, 1, d] * T2[1, 0] + dSf[i, 0, 2, d] * T2[2, 0]
                x10 = dSf[i, 1, 0, d] * T2[0, 0] + dSf[i, 1, 1, d] * T2[1, 0] + dSf[i, 1, 2, d] * T2[2, 0]
                x20 = dSf[i, 2, 0, d] * T2[0, 0] + dSf[i, 2, 1, d] * T2[1, 0] + dSf[i, 2, 2, d] * T2[2, 0]
                x01 = dSf[i, 0, 0, d] * T2[0, 1] + dSf[i, 0, 1, d] * T2[1, 1] + dSf[i, 0, 2, d] * T2[2, 1]
                x11 = dSf[i, 1, 0, d] * T2[0, 1] + dSf[i, 1, 1, d] * T2[1, 1] + dSf[i, 1, 2, d] * T2[2, 1]
                x21 = dSf[i, 2, 0, d] * T2[0, 1] + dSf[i, 2, 1, d] * T2[1, 1] + dSf[i, 2, 2, d] * T2[2, 1]
                s00 = T2[0, 0] * x00 + T2[1, 0] * x10 + T2[2, 0] * x20
                s01 = T2[0, 0] * x01 + T2[1, 0] * x11 + T2[2, 0] * x21
                s10 = T2[0, 1] * x00 + T2[1, 1] * x10 + T2[2, 1] * x20
                s11 = T2[0, 1] * x01 + T2[1, 1] * x11 + T2[2, 1] * x21
                da = -dot0 * nMT[0] - TMn[0] * dot0 + s00 + dk * TPT[0, 0] - kap * (dot0 * nT[0] + nT[0] * dot0)
                dq01 = -dot0 * nMT[1] - TMn[0] * dot1 + s01 + dk * TPT[0, 1] - kap * (dot0 * nT[1] + nT[0] * dot1)
                dq10 = -dot1 * nMT[0] - TMn[1] * dot0 + s10 + dk * TPT[1, 0] - kap * (dot1 * nT[0] + nT[1] * dot0)
                dd2 = -dot1 * nMT[1] - TMn[1] * dot1 + s11 + dk * TPT[1, 1] - kap * (dot1 * nT[1] + nT[1] * dot1)
                dbb = 0.5 * (dq01 + dq10)
                if kind2 == 2:  # dKp = -Kp dK Kp
                    m00 = da * Kp[0, 0] + dbb * Kp[1, 0]
                    m01 = da * Kp[0, 1] + dbb * Kp[1, 1]
                    m10 = dbb * Kp[0, 0] + dd2 * Kp[1, 0]
                    m11 = dbb * Kp[0, 1] + dd2 * Kp[1, 1]
                    p00 = -(Kp[0, 0] * m00 + Kp[0, 1] * m10)
                    p01 = -(Kp[0, 0] * m01 + Kp[0, 1] * m11)
                    p10 = -(Kp[1, 0] * m00 + Kp[1, 1] * m10)
                    p11 = -(Kp[1, 0] * m01 + Kp[1, 1] * m11)
                elif kind2 == 1:
                    dmean = 0.5 * (da + dd2)
                    drad = (0.25 * (ka - kd) * (da - dd2) + kb * dbb) / rad
                    dbig, dsmall = dmean + sg * drad, dmean - sg * drad
                    gap = big - small
                    dgap = dbig - dsmall
                    pr00, pr01, pr11 = Kp[0, 0] * big, Kp[0, 1] * big, Kp[1, 1] * big
                    dp00 = (da - dsmall) / gap - pr00 * dgap / gap
                    dp01 = dbb / gap - pr01 * dgap / gap
                    dp11 = (dd2 - dsmall) / gap - pr11 * dgap / gap
                    p00 = dp00 / big - Kp[0, 0] * dbig / big
                    p01 = dp01 / big - Kp[0, 1] * dbig / big
                    p10 = p01
                    p11 = dp11 / big - Kp[1, 1] * dbig / big
                else:
                    p00 = p01 = p10 = p11 = 0.0
                # dcdot = dT2 Kp y + T2 dKp y + T2 Kp dT2^T rhs + T2 Kp T2^T drhs
                dy0 = -dot0 * nrhs + (T2[0, 0] * dr0 + T2[1, 0] * dr1 + T2[2, 0] * dr2)
                dy1 = -dot1 * nrhs + (T2[0, 1] * dr0 + T2[1, 1] * dr1 + T2[2, 1] * dr2)
                z0 = p00 * y[0] + p01 * y[1] + Kp[0, 0] * dy0 + Kp[0, 1] * dy1
                z1 = p10 * y[0] + p11 * y[1] + Kp[1, 0] * dy0 + Kp[1, 1] * dy1
                nk = dot0 * ky0 + dot1 * ky1
                for a in range(3):
                    dcdot[i, a, d] = -ni[a] * nk + T2[a, 0] * z0 + T2[a, 1] * z1
        # Adams–Bashforth 2 (Euler on the first step), then back onto the unit sphere of ray directions
        bb = 0.5 * dt / dt_prev if k > 0 else 0.0
        for i in range(n):
            x0 = c[i, 0] + ((1.0 + bb) * cdot[i, 0] - bb * cprev[i, 0]) * dt
            x1 = c[i, 1] + ((1.0 + bb) * cdot[i, 1] - bb * cprev[i, 1]) * dt
            x2 = c[i, 2] + ((1.0 + bb) * cdot[i, 2] - bb * cprev[i, 2]) * dt
            xn = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
            s[i, 0], s[i, 1], s[i, 2] = x0 / xn, x1 / xn, x2 / xn
            for d in range(D):
                dx0 = dc[i, 0, d] + ((1.0 + bb) * dcdot[i, 0, d] - bb * dcprev[i, 0, d]) * dt
                dx1 = dc[i, 1, d] + ((1.0 + bb) * dcdot[i, 1, d] - bb * dcprev[i, 1, d]) * dt
                dx2 = dc[i, 2, d] + ((1.0 + bb) * dcdot[i, 2, d] - bb * dcprev[i, 2, d]) * dt
                sd = s[i, 0] * dx0 + s[i, 1] * dx1 + s[i, 2] * dx2
                ds[i, 0, d] = (dx0 - s[i, 0] * sd) / xn
                ds[i, 1, d] = (dx1 - s[i, 1] * sd) / xn
                ds[i, 2, d] = (dx2 - s[i, 2] * sd) / xn
            for a in range(3):
                cprev[i, a] = cdot[i, a]
                for d in range(D):
                    dcprev[i, a, d] = dcdot[i, a, d]
        dt_prev = dt
    return res, S, Vo, Hfo, gfo, cfo, dSo, dEo
