"""The baseline a user would write: ``scipy.optimize.least_squares`` over all unknowns.

Unknowns: the chart parameters ``u (n, 2)`` and, per sample, the object twist (6) and the free contact
velocities (``k_i`` per finger). Residual: the whitened stacked eq. 6, the same objective as
:mod:`kincontact.measure` before elimination. Used by the benchmark and by a test that both solutions agree.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from .contact import free_basis
from .measure import Problem


def _unpack(x, n, m, ks):
    u = x[: 2 * n].reshape(n, 2)
    rest = x[2 * n :].reshape(m, 6 + sum(ks))
    return u, rest[:, :6], rest[:, 6:]


def residual(x, pb: Problem):
    sc = pb.scene
    n, m = pb.n, pb.m
    ks = [ct.n_free for ct in sc.contact_types]
    u, V, W_ = _unpack(x, n, m, ks)
    from .surfaces import direction_from_params

    s = direction_from_params(u)
    out = np.empty((m, n, 6))
    off = 0
    for i, (surf, ct) in enumerate(zip(sc.surfaces, sc.contact_types)):
        c = surf.point(s[i])
        nt = surf.normal(c)
        d = pb.R[:, i] @ c
        nw = pb.R[:, i] @ nt
        Psi = free_basis(ct, d, nw)
        Bw = np.einsum("mij,mjk,mk->mi", pb.W[:, i], Psi, W_[:, off : off + ks[i]])
        out[:, i] = pb.z[:, i] - np.einsum("mij,mj->mi", pb.A[:, i], V) - Bw
        off += ks[i]
    return out.reshape(-1)


def sparsity(pb: Problem):
    n, m = pb.n, pb.m
    per = 6 + sum(ct.n_free for ct in pb.scene.contact_types)
    S = lil_matrix((m * n * 6, 2 * n + m * per), dtype=int)
    for j in range(m):
        rows = slice(j * n * 6, (j + 1) * n * 6)
        S[rows, : 2 * n] = 1
        S[rows, 2 * n + j * per : 2 * n + (j + 1) * per] = 1
    return S


def solve(pb: Problem, u0, use_sparsity: bool = True, **kw):
    """Solve with least_squares from chart parameters ``u0 (n, 2)``; linear unknowns start at zero."""
    n, m = pb.n, pb.m
    per = 6 + sum(ct.n_free for ct in pb.scene.contact_types)
    x0 = np.concatenate([np.asarray(u0, float).reshape(-1), np.zeros(m * per)])
    opts: dict[str, Any] = dict(method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    opts.update(kw)
    if use_sparsity:
        opts["jac_sparsity"] = sparsity(pb)
    res = least_squares(residual, x0, args=(pb,), **opts)
    u, _, _ = _unpack(res.x, n, m, [ct.n_free for ct in pb.scene.contact_types])
    return u, res
