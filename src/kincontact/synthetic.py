"""Synthetic identification data: fingertip motions consistent with fixed contacts (for tests and benchmarks).

The fingertips are placed around an object centre with their contacts facing it; each sample perturbs
the tip poses, draws a random object twist and a random allowed relative twist per finger (the contact
type's free directions), and reports the fingertip twists that follow (``LOCAL_WORLD_ALIGNED``).
Conventions: ``docs/conventions.md``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .contact import free_basis
from .logs import FingertipLog
from .scene import Scene
from .surfaces import direction_from_params

__all__ = ["synthetic_log", "default_grasp_u"]


def default_grasp_u(n: int) -> np.ndarray:
    """Chart parameters ``(n, 2)`` of the paper's grasp generalised to ``n`` fingers (rad)."""
    u = np.zeros((n, 2))
    u[:, 1] = np.deg2rad(30.0)
    u[0, 1] = np.deg2rad(60.0)
    return u


def synthetic_log(
    scene: Scene,
    u: np.ndarray | None = None,
    m: int = 50,
    *,
    rng: np.random.Generator | int | None = 0,
    pose_spread: float = 0.05,
    object_radius: float = 0.035,
    rel_scale: float = 0.3,
    noise: float = 0.0,
    s: np.ndarray | None = None,
    rigid: bool = False,
    normal_tilt: float = 0.4,
) -> tuple[FingertipLog, dict]:
    """A fingertip log of ``m`` samples whose contacts stay at chart parameters ``u (n, 2)`` (rad).

    ``pose_spread`` (rad) is the amount the tip orientations vary over the samples (0: one configuration,
    infinitesimal motions only); ``rel_scale`` (rad/s) the size of the relative motion at the contacts
    (``rigid=True``: none, hand and object move as one body); ``noise`` the standard deviation of white
    noise added to the whitened twists (``diag(L² I, I)`` scaled, i.e. ``noise * L`` m/s linear and
    ``noise`` rad/s angular), whose covariance is attached to the log when ``noise > 0``.
    Returns ``(log, truth)`` with ``truth`` holding ``s (n,3)``, ``u (n,2)``, ``contact_point_tip (n,3)``,
    ``contact_point_world (m,n,3)``, ``normal_world (m,n,3)``, ``object_twist (m,6)`` (``WORLD``).
    """
    rng = np.random.default_rng(rng)
    n = scene.n
    if s is None:
        u = default_grasp_u(n) if u is None else np.asarray(u, dtype=float)
        s = direction_from_params(u)
    s = s / np.linalg.norm(s, axis=-1, keepdims=True)
    c_tip = np.stack([sf.point(s[i]) for i, sf in enumerate(scene.surfaces)])
    n_tip = np.stack([sf.normal(c_tip[i]) for i, sf in enumerate(scene.surfaces)])
    # nominal placement: contact normals point at the object centre from directions spread around it
    az = 2 * np.pi * np.arange(n) / n + 0.3
    el = 0.25 * np.sin(np.arange(n) * 1.7)
    dirs = np.stack([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)], axis=-1)  # object normals
    R0 = []
    for i in range(n):
        # rotate the tip so that its normal at the contact points along -dirs[i], random roll about it
        tilt = Rotation.from_rotvec(np.cross(dirs[i], rng.normal(size=3)) * normal_tilt / 1.5)
        target = tilt.apply(-dirs[i])
        a = Rotation.align_vectors(target[None], n_tip[i][None])[0]
        roll = Rotation.from_rotvec(target * rng.uniform(-np.pi, np.pi))
        R0.append((roll * a).as_matrix())
    R0 = np.array(R0)
    L = scene.L
    m = int(m)
    R = np.empty((m, n, 3, 3))
    p = np.empty((m, n, 3))
    V = np.empty((m, n, 6))
    Vo = np.empty((m, 6))
    for j in range(m):
        Rj = Rotation.from_rotvec(rng.normal(scale=pose_spread, size=3)).as_matrix()
        o = rng.normal(scale=0.2 * object_radius, size=3)
        wo = rng.normal(size=3)
        vo = rng.normal(scale=L, size=3) - np.cross(wo, o)  # WORLD twist: velocity of the point at the origin
        Vo[j] = np.concatenate([vo, wo])
        for i in range(n):
            Ri = Rj @ Rotation.from_rotvec(rng.normal(scale=pose_spread, size=3)).as_matrix() @ R0[i]
            ci = o + Rj @ (object_radius * dirs[i])
            pi = ci - Ri @ c_tip[i]
            R[j, i], p[j, i] = Ri, pi
            # object twist at the tip origin (LWA), minus an allowed relative twist
            Vi = np.concatenate([vo + np.cross(wo, pi), wo])
            if not rigid:
                Psi = free_basis(scene.contact_types[i], Ri @ c_tip[i], Ri @ n_tip[i])
                wrel = rng.normal(scale=rel_scale, size=Psi.shape[-1])
                if scene.contact_types[i].value == "sliding":
                    wrel = wrel * L
                Vi = Vi - Psi @ wrel
            V[j, i] = Vi
    cov = None
    if noise > 0:
        sd = np.concatenate([np.full(3, noise * L), np.full(3, noise)])
        V = V + rng.normal(size=V.shape) * sd
        cov = np.broadcast_to(np.diag(sd**2), (m, n, 6, 6))
    t = np.arange(m) * 0.01
    log = FingertipLog(t, p, R, V[..., :3], V[..., 3:], scene.finger_names, cov)
    truth = {
        "s": s,
        "u": np.stack([sf.params(c_tip[i]) for i, sf in enumerate(scene.surfaces)]),
        "contact_point_tip": c_tip,
        "contact_point_world": p + np.einsum("mfij,fj->mfi", R, c_tip),
        "normal_world": np.einsum("mfij,fj->mfi", R, n_tip),
        "object_twist": Vo,
    }
    return log, truth
