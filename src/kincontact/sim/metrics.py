"""Measures of a simulated run against its ground truth: how far the contacts rolled, angles between
normals, and the velocity-free references an estimator must beat."""

from __future__ import annotations

import numpy as np

__all__ = [
    "angle_deg",
    "references",
    "rolling_distance",
]

def rolling_distance(truth: dict) -> np.ndarray:
    """Per finger and segment: how far (m) the true contact moved over the tip, as the span (max distance
    from the segment's first in-contact point) ``(n_segments, n)``; NaN where never in contact."""
    pt, inc, seg = truth["contact_point_tip"], truth["in_contact"], truth["segment_index"]
    nseg = int(seg.max()) + 1
    out = np.full((nseg, pt.shape[1]), np.nan)
    for k in range(nseg):
        for i in range(pt.shape[1]):
            sel = (seg == k) & inc[:, i]
            if sel.sum() < 2:
                continue
            P = pt[sel, i]
            out[k, i] = np.max(np.linalg.norm(P - P[0], axis=-1))
    return out


def angle_deg(a, b):
    c = np.einsum("...i,...i->...", a, b) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def references(truth, surfaces, tip_rot, tip_pos):
    """Velocity-free references (tip coordinates, and world normals).

    * ``fixed point``: the run's mean true contact point (tip frame), projected onto the tip surface;
    * ``facing object centre``: the tip point whose normal faces the *true* object centre (an oracle: for a
      sphere this is the exact contact up to the penetration);
    * ``facing grasp centre``: the tip point facing the centroid of the tip origins (joint angles only; the
      observer's initial guess).
    """
    pt, inc = truth["contact_point_tip"], truth["in_contact"]
    c = truth["object_pos"]
    R, P = tip_rot, tip_pos
    m, n = inc.shape
    out = {
        k: (np.full((m, n, 3), np.nan), np.full((m, n, 3), np.nan)) for k in ("fixed point", "facing object centre", "facing grasp centre")
    }
    g = P.mean(axis=1)
    for i, s in enumerate(surfaces):
        mean = np.nanmean(pt[inc[:, i], i], axis=0) if inc[:, i].any() else np.array([0, 0, 1.0])
        fp = s.project(mean)
        out["fixed point"][0][:, i] = fp
        out["fixed point"][1][:, i] = np.einsum("mij,j->mi", R[:, i], s.normal(fp))
        for key, centre in (("facing object centre", c), ("facing grasp centre", g)):
            d = np.einsum("mji,mj->mi", R[:, i], centre - P[:, i])
            sp = s.point(s.support_direction(d))
            out[key][0][:, i] = sp
            out[key][1][:, i] = np.einsum("mij,mj->mi", R[:, i], s.normal(sp))
    return out
