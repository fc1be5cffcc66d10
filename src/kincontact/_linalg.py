"""Lean batched kernels for tiny vectors and matrices (the solver's hot path).

numpy's general routines (``np.cross``, ``np.linalg.inv`` on 2x2/3x3, ...) carry a per-call overhead
that dominates for the small stacks used here; these closed forms do the same in a few array operations.
"""

from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (broadcasting)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    c0 = a1 * b2 - a2 * b1
    out = np.empty(c0.shape + (3,))
    out[..., 0] = c0
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


EYE2 = np.eye(2)
EYE3 = np.eye(3)
EYE6 = np.eye(6)


def normalize(x: np.ndarray) -> np.ndarray:
    """``x / |x|`` over the last axis (``x`` any array-like)."""
    x = np.asarray(x, dtype=float)
    return x / np.sqrt(np.sum(x * x, axis=-1, keepdims=True))


def skew_into(out: np.ndarray, a: np.ndarray) -> None:
    """Write ``[a]×`` into ``out[..., :3, :3]`` (``out`` pre-zeroed where needed)."""
    out[..., 0, 1] = -a[..., 2]
    out[..., 0, 2] = a[..., 1]
    out[..., 1, 0] = a[..., 2]
    out[..., 1, 2] = -a[..., 0]
    out[..., 2, 0] = -a[..., 1]
    out[..., 2, 1] = a[..., 0]
    out[..., 0, 0] = 0.0
    out[..., 1, 1] = 0.0
    out[..., 2, 2] = 0.0


def inv_small(M: np.ndarray) -> np.ndarray:
    """Inverse of stacked 2x2 or 3x3 matrices by the adjugate (callers guarantee invertibility)."""
    k = M.shape[-1]
    if k == 2:
        a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
        det = a * d - b * c
        out = np.empty_like(M)
        out[..., 0, 0] = d
        out[..., 0, 1] = -b
        out[..., 1, 0] = -c
        out[..., 1, 1] = a
        return out / det[..., None, None]
    if k == 3:
        c0 = cross(M[..., 1, :], M[..., 2, :])
        c1 = cross(M[..., 2, :], M[..., 0, :])
        c2 = cross(M[..., 0, :], M[..., 1, :])
        det = np.sum(M[..., 0, :] * c0, axis=-1)
        adj = np.stack([c0, c1, c2], axis=-1)
        return adj / det[..., None, None]
    return np.linalg.inv(M)


def tangent_mahalanobis2(C: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance of offsets ``e (..., 3)`` under point covariances ``C (..., 3, 3)`` of a
    contact on a surface, with the rank-2 pseudo-inverse: the two largest eigen-directions (the tangent
    plane). The third (the normal, ~0) is left out, so a rounding-level normal variance cannot blow the
    distance up; an offset along a zero-variance direction gives ``inf``. ``C`` must be finite."""
    C = 0.5 * (C + np.swapaxes(C, -1, -2))
    w, V = np.linalg.eigh(C)
    w2 = w[..., 1:]
    proj = np.einsum("...ik,...i->...k", V[..., :, 1:], e)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(w2 > 0, proj**2 / np.where(w2 > 0, w2, 1.0), np.where(np.abs(proj) > 0, np.inf, 0.0))
    return terms.sum(axis=-1)


def chi2_ppf(q, k):
    """Quantile ``q`` of the χ² distribution with ``k`` degrees of freedom (``scipy.stats.chi2.ppf``, from
    ``scipy.special`` whose import costs a tenth of ``scipy.stats``'; arrays broadcast)."""
    from scipy.special import chdtri

    return chdtri(np.asarray(k, dtype=float), 1.0 - np.asarray(q, dtype=float))
