"""A test of the estimated contacts against the object's shape: a convex object lies on one side of each contact.

The contact model assumes a convex object (curvature ≥ 0 at every contact, ``docs/conventions.md``). A
convex body lies in the half-space in front of its tangent plane at every point of its surface, and the
outward tip normal ``n_i`` at finger ``i``'s contact ``p_i`` points into that half-space (the tip touches
the object from outside). So every other touching finger's contact lies in front of it:

    ``d_ij = n_i · (p_j − p_i) ≥ 0``   (world frame, m).

On a 35 mm sphere held by four Allegro tips the true ``d_ij`` are 1.7–48 mm. A contact estimated on the
wrong side of its tip (the back of a 12 mm sphere tip is 24 mm from the front) turns the others' ``d_ij``
negative by tens of millimetres: no convex object touches the fingers there. The model that the estimate
comes from does not fit the data at that finger, whatever its covariance says.

The test propagates the reported covariances to ``d_ij`` to first order: with ``S_i`` the tip's shape operator
(``dn/dp``, world axes) and ``Σ_i`` the contact point's covariance,
``var d_ij = a_ijᵀ Σ_i a_ij + n_iᵀ Σ_j n_i`` with ``a_ij = S_i (p_j − p_i) − n_i``. Finger ``i``'s contact
is **impossible** at a sample when ``d_ij < −z √var d_ij`` for some other finger ``j`` in contact.
Where finger ``j``'s own contact is uncertain (a standard deviation of the tip's size) that test has no
power, but ``p_j`` lies on tip ``j`` whatever its estimate: within its reach ``ρ_j`` of the tip frame's origin
``c_j``, so ``d_ij ≤ n_i · (c_j − p_i) + ρ_j``, and that bound below ``−z`` standard deviations (from finger
``i``'s covariance alone) makes ``i`` impossible too. The tips' poses are taken as exact (their error from
the joint noise is below the points' own).
"""

from __future__ import annotations

import numpy as np

from .result import ObserverResult
from .scene import Scene
from .surfaces import Surface, fibonacci_directions

__all__ = ["behind", "impossible", "mark_undetermined", "reach"]


def reach(surf: Surface) -> float:
    """The largest distance (m) of a point of the tip surface ``surf`` from its frame's origin (sampled over
    2000 ray directions, plus 1 % for the directions between them)."""
    return 1.01 * float(np.max(np.linalg.norm(surf.point(fibonacci_directions(2000)), axis=1)))


def behind(points: np.ndarray, normals: np.ndarray, shape: np.ndarray, cov: np.ndarray, in_contact: np.ndarray,
           centres: np.ndarray | None = None, reaches: np.ndarray | None = None):
    """How far the other touching fingers' contacts lie behind each finger's tangent plane.

    ``points, normals (m, n, 3)``: the contacts and the outward tip normals there (world frame, m);
    ``shape (m, n, 3, 3)``: the tips' shape operators at the contacts (1/m, world axes); ``cov (m, n, 3, 3)``:
    the points' covariances (m², world axes); ``in_contact (m, n)``: the fingers that touch. With ``centres
    (m, n, 3)`` (the tip frames' origins, world, m) and ``reaches (n,)`` (m: every point of tip ``j`` lies within
    ``reaches[j]`` of its origin, :func:`reach`) each pair is also tested whatever finger ``j``'s point: its largest possible
    depth ``n_i · (c_j − p_i) + reach_j`` over its own standard deviation from finger ``i``'s covariance alone
    (the test keeps its power when ``j``'s contact is itself uncertain); the pair's score is the lower one.

    Returns ``score (m, n)``: per finger the smallest score ``d_ij / √var d_ij`` over the other fingers in
    contact (module docstring; +inf where there is none or the finger is out of contact), and ``depth (m, n)``
    m: the ``d_ij`` of that pair.
    """
    m, n = points.shape[:2]
    score = np.full((m, n), np.inf)
    depth = np.full((m, n), np.inf)

    def z_of(x, var):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(var > 0, x / np.sqrt(np.maximum(var, 0.0)), np.where(x < 0, -np.inf, np.inf))

    for i in range(n):
        for j in range(n):
            if j == i:
                continue
            d = points[:, j] - points[:, i]
            dij = np.einsum("mk,mk->m", normals[:, i], d)
            a = np.einsum("mkl,ml->mk", shape[:, i], d) - normals[:, i]
            var = np.einsum("mk,mkl,ml->m", a, cov[:, i], a) + np.einsum("mk,mkl,ml->m", normals[:, i], cov[:, j], normals[:, i])
            z = z_of(dij, var)
            if centres is not None and reaches is not None:
                dc = centres[:, j] - points[:, i]
                ac = np.einsum("mkl,ml->mk", shape[:, i], dc) - normals[:, i]
                z = np.minimum(z, z_of(np.einsum("mk,mk->m", normals[:, i], dc) + reaches[j], np.einsum("mk,mkl,ml->m", ac, cov[:, i], ac)))
            lower = in_contact[:, i] & in_contact[:, j] & (z < score[:, i])
            score[lower, i] = z[lower]
            depth[lower, i] = dij[lower]
    return score, depth


def impossible(points: np.ndarray, normals: np.ndarray, shape: np.ndarray, cov: np.ndarray, in_contact: np.ndarray,
               z: float, centres: np.ndarray | None = None, reaches: np.ndarray | None = None) -> np.ndarray:
    """``(m, n)`` the fingers whose contact no convex object can have (:func:`behind`, same arguments): another
    touching finger's contact more than ``z`` standard deviations behind its tangent plane.

    One wrong contact puts the others behind its own tangent plane and may put itself behind theirs; the
    most significant violation is blamed first: per sample the finger with the lowest score is marked, left
    out (it neither tests nor is tested), and the rest tested again, until no score is below ``−z``."""
    m, n = in_contact.shape
    bad = np.zeros((m, n), dtype=bool)
    active = np.asarray(in_contact, dtype=bool).copy()
    rows = np.arange(m)
    for _ in range(n):
        score = behind(points, normals, shape, cov, active, centres, reaches)[0]
        worst = np.argmin(score, axis=1)
        new = score[rows, worst] < -float(z)
        if not new.any():
            break
        bad[rows[new], worst[new]] = True
        active[rows[new], worst[new]] = False
    return bad


def mark_undetermined(res: ObserverResult, scene: Scene, tip_rot: np.ndarray, z: float | None, max_point_std: float | None):
    """Mark what the data do not determine in an estimator's result ``res`` (the points stay):

    * a contact that is impossible (:func:`impossible` with ``z``, tip rotations ``tip_rot (m, n, 3, 3)``;
      None: not tested);
    * a contact whose point standard deviation exceeds ``max_point_std`` times the tip's size along some
      direction (None: not tested): its covariance's linearisation (the tangent plane) does not reach around the tip, so the
      covariance cannot say where on the tip's section along that direction, far side included, it is.

    Either may be anywhere on the tip's side. It is marked in ``res.init["undetermined"] (m, n)`` (the
    impossible ones also in ``res.init["impossible"]``), and the tip's squared size is added to
    ``res.point_cov_tip`` (changed in place) in the tangent plane (every tangent direction for an impossible
    one, the wide directions for a wide one), so that the reported standard deviation is at least the tip's
    size there; the covariance stays in the tangent plane (``docs/conventions.md``). Returns ``(impossible,
    undetermined)``, both False for fingers out of contact; with both tests off (``z`` and ``max_point_std``
    None) both False everywhere and ``res`` untouched."""
    inc = np.asarray(res.in_contact, dtype=bool)
    C, c = res.point_cov_tip, res.contact_point_tip
    m, n = inc.shape
    bad = np.zeros((m, n), dtype=bool)
    if z is None and max_point_std is None:
        return bad, bad.copy()
    if z is not None:
        shape = np.stack([surf.shape_operator(c[:, i]) for i, surf in enumerate(scene.surfaces)], axis=1)
        Rt = np.swapaxes(tip_rot, -1, -2)
        centres = res.contact_point_world - np.einsum("mnij,mnj->mni", tip_rot, c)
        bad = impossible(res.contact_point_world, res.normal_world, tip_rot @ shape @ Rt, tip_rot @ C @ Rt, inc, z, centres,
                         np.array([reach(surf) for surf in scene.surfaces]))
    und = bad.copy()
    for i, surf in enumerate(scene.surfaces):
        k = np.flatnonzero(inc[:, i] & np.all(np.isfinite(C[:, i]), axis=(-2, -1)))
        lam, vec = np.linalg.eigh(0.5 * (C[k, i] + np.swapaxes(C[k, i], -1, -2)))
        wide = lam > (np.inf if max_point_std is None else max_point_std * surf.size) ** 2  # (k, 3); the smallest: the normal's (~0)
        add = np.einsum("kaj,kj,kbj->kab", vec, wide.astype(float), vec)
        nrm = surf.normal(c[k, i])
        add[bad[k, i]] = np.eye(3) - nrm[bad[k, i], :, None] * nrm[bad[k, i], None, :]
        C[k, i] += surf.size**2 * add
        und[k, i] |= wide.any(axis=1)
    res.init["impossible"] = bad
    res.init["undetermined"] = und
    return bad, und
