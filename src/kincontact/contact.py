"""Kinematics of contact (paper eqs. 2–6): contact types, adjoint, contact Jacobian, rolling rates.

Twists are (v, ω), see ``docs/conventions.md``. The *relative twist* of finger ``i`` is the twist of the
object minus the twist of the fingertip; a contact type restricts it to a subspace spanned by the columns
of :func:`free_basis`.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from ._linalg import cross, skew_into
from ._validate import as_array
from .errors import InputError
from .surfaces import tangent_basis

__all__ = [
    "ContactType",
    "skew",
    "adjoint",
    "contact_frame",
    "contact_jacobian",
    "free_basis",
    "rolling_rates",
    "relative_curvature_pinv",
    "CURVATURE_RCOND",
]


class ContactType(str, Enum):
    """Contact type of one finger (paper, section 3.1)."""

    #: ``v_z = ω_x = ω_y = ω_z = 0``: the tip slides over the object without rotating relative to it
    SLIDING = "sliding"
    #: ``v = 0, ω_z = 0``: rolling about tangent axes, no spin about the normal ("plain rolling")
    ROLLING = "rolling"
    #: ``v = 0``: rolling with twist (soft-finger-like kinematics: any rotation about the contact point)
    ROLLING_TWIST = "rolling_twist"

    @classmethod
    def parse(cls, value: "ContactType | str", where: str = "contact") -> "ContactType":
        """The contact type named by ``value``; raises :class:`InputError` for an unknown name."""
        if isinstance(value, ContactType):
            return value
        try:
            return cls(str(value).strip().lower())
        except ValueError:
            raise InputError(
                f"{where}: unknown contact type {value!r} (expected one of {', '.join(c.value for c in cls)})"
            ) from None

    @property
    def n_free(self) -> int:
        """Number of free components of the contact velocity (6 − l)."""
        return 3 if self is ContactType.ROLLING_TWIST else 2

    @property
    def n_constraints(self) -> int:
        """Number ``l`` of constrained components of the contact velocity."""
        return 6 - self.n_free


def _vectors(a, name: str) -> np.ndarray:
    a = as_array(a, name, finite=False)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise InputError(f"{name}: expected vectors of shape (..., 3), got {a.shape}")
    return a


def _matrices(a, name: str) -> np.ndarray:
    a = as_array(a, name, finite=False)
    if a.ndim < 2 or a.shape[-2:] != (3, 3):
        raise InputError(f"{name}: expected matrices of shape (..., 3, 3), got {a.shape}")
    return a


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[a]× (..., 3, 3)`` of vectors ``a (..., 3)``: ``[a]× b = a × b``."""
    a = _vectors(a, "skew: a")
    z = np.zeros(a.shape[:-1])
    return np.stack(
        [
            np.stack([z, -a[..., 2], a[..., 1]], axis=-1),
            np.stack([a[..., 2], z, -a[..., 0]], axis=-1),
            np.stack([-a[..., 1], a[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def adjoint(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Adjoint ``Ad(R, p) = [[R, [p]× R], [0, R]] (..., 6, 6)`` of poses ``(R (..., 3, 3), p (..., 3))``.

    Maps a ``LOCAL`` twist (v, ω) of the frame with pose ``(R, p)`` to a ``WORLD`` twist (the paper's γ₂⁻¹).
    """
    R = _matrices(R, "adjoint: R")
    p = _vectors(p, "adjoint: p")
    out = np.zeros(np.broadcast_shapes(R.shape[:-2], p.shape[:-1]) + (6, 6))
    out[..., :3, :3] = R
    out[..., :3, 3:] = skew(p) @ R
    out[..., 3:, 3:] = R
    return out


def contact_frame(R_world_tip, p_world_tip, R_tip_contact, p_tip_contact) -> tuple[np.ndarray, np.ndarray]:
    """Pose of the contact frame in the world, ``(R_world_contact, p_world_contact)``, by composition."""
    R = np.asarray(R_world_tip) @ np.asarray(R_tip_contact)
    p = np.asarray(p_world_tip) + np.einsum("...ij,...j->...i", R_world_tip, p_tip_contact)
    return R, p


def contact_jacobian(R_world_contact: np.ndarray, p_world_contact: np.ndarray) -> np.ndarray:
    """The paper's contact Jacobian ``J_c (..., 6, 6)``: contact velocity (``LOCAL`` twist of the contact
    frame) to ``WORLD`` twist, i.e. :func:`adjoint` of the contact frame's pose."""
    return adjoint(R_world_contact, p_world_contact)


def free_basis(ctype: ContactType, d: np.ndarray, n: np.ndarray, T: np.ndarray | None = None) -> np.ndarray:
    """Columns spanning the allowed relative twists of one finger, ``(..., 6, k)``.

    The relative twist (object minus fingertip) is written ``LOCAL_WORLD_ALIGNED`` at the tip origin;
    ``d (..., 3)`` is the contact point minus the tip origin and ``n (..., 3)`` the outward tip normal, both
    in world axes; ``T (..., 3, 2)`` an orthonormal tangent basis (computed from ``n`` if omitted).
    Columns: ``rolling_twist`` ``[[d]×; I]`` (k = 3), ``rolling`` ``[[d]× T; T]`` (k = 2), ``sliding``
    ``[T; 0]`` (k = 2). The span, not the particular columns, is what the contact type fixes.
    """
    ctype = ContactType.parse(ctype, "free_basis: ctype")
    return free_basis_and_tangent(ctype, _vectors(d, "free_basis: d"), _vectors(n, "free_basis: n"), T)[0]


def free_basis_and_tangent(ctype: ContactType, d: np.ndarray, n: np.ndarray, T: np.ndarray | None = None):
    """:func:`free_basis` and the tangent basis it used (``None`` for ``rolling_twist``), for the solver's hot path."""
    lead = d.shape[:-1]
    if ctype is ContactType.ROLLING_TWIST:
        Psi = np.zeros(lead + (6, 3))
        skew_into(Psi[..., :3, :], d)
        Psi[..., 3, 0] = Psi[..., 4, 1] = Psi[..., 5, 2] = 1.0
        return Psi, None
    if T is None:
        T = tangent_basis(n)
    Psi = np.zeros(lead + (6, 2))
    if ctype is ContactType.ROLLING:
        Psi[..., :3, :] = np.swapaxes(cross(d[..., None, :], np.swapaxes(T, -1, -2)), -1, -2)
        Psi[..., 3:, :] = T
    elif ctype is ContactType.SLIDING:
        Psi[..., :3, :] = T
    else:  # pragma: no cover - enum is closed
        raise InputError(f"unknown contact type {ctype!r}")
    return Psi, T


#: Relative cutoff of :func:`relative_curvature_pinv`: a principal relative curvature smaller than this
#: fraction of the largest one counts as zero (a radius of relative curvature a million times larger
#: than the tightest one is, for rolling, a flat direction).
CURVATURE_RCOND = 1e-6


def relative_curvature_pinv(S_f: np.ndarray, S_o: np.ndarray, n: np.ndarray, rcond: float = CURVATURE_RCOND) -> np.ndarray:
    """Least-norm inverse ``(S_f + S_o)⁺ (..., 3, 3)`` of the relative curvature on the tangent plane (m).

    ``S_f``, ``S_o (..., 3, 3)`` are the shape operators of finger and object at the contact (1/m, in
    one common set of axes, each with respect to its own outward normal), ``n (..., 3)`` the finger's
    outward unit normal. The sum is restricted to the plane orthogonal to ``n`` and pseudo-inverted
    there: a principal direction whose relative curvature is at most ``rcond`` times the largest one
    (in magnitude) is treated as flat and gets a zero inverse, as does the normal direction. Montana's
    contact equations have no unique solution along a flat direction (a cylinder on a plane, moved
    along its axis: the contact line does not pick a point); the least-norm solution assigns the
    contact no motion there instead of an infinite one. Where both principal curvatures are kept this
    is the ordinary inverse on the tangent plane. Closed form per 2x2 block (the hot paths call it on
    large stacks).
    """
    n = _vectors(n, "relative_curvature_pinv: n")
    T = tangent_basis(n / np.linalg.norm(n, axis=-1, keepdims=True))  # (..., 3, 2)
    H = _matrices(S_f, "relative_curvature_pinv: S_f") + _matrices(S_o, "relative_curvature_pinv: S_o")
    K = np.swapaxes(T, -1, -2) @ H @ T
    a, d = K[..., 0, 0], K[..., 1, 1]
    b = 0.5 * (K[..., 0, 1] + K[..., 1, 0])
    mean = 0.5 * (a + d)
    rad = np.hypot(0.5 * (a - d), b)
    big = np.where(mean >= 0, mean + rad, mean - rad)  # eigenvalue of larger magnitude
    small = np.where(mean >= 0, mean - rad, mean + rad)
    keep_big = np.abs(big) > 0
    keep_small = np.abs(small) > rcond * np.abs(big)
    with np.errstate(divide="ignore", invalid="ignore"):
        det = a * d - b * b
        # both kept: the inverse by the adjugate; only the larger: its eigenprojector over its eigenvalue
        both = np.stack([np.stack([d, -b], -1), np.stack([-b, a], -1)], -2) / det[..., None, None]
        Ksym = np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2)
        proj = (Ksym - small[..., None, None] * np.eye(2)) / (big - small)[..., None, None]
        one = proj / big[..., None, None]
    Kp = np.where(keep_small[..., None, None], both, np.where(keep_big[..., None, None], one, 0.0))
    return T @ Kp @ np.swapaxes(T, -1, -2)


def rolling_rates(
    S_f: np.ndarray, S_o: np.ndarray, n: np.ndarray, v: np.ndarray, w: np.ndarray, rcond: float = CURVATURE_RCOND
) -> tuple[np.ndarray, np.ndarray]:
    """Velocities of the contact point over the finger and over the object (Montana's contact equations).

    All arguments in one common set of axes (e.g. world): ``S_f``, ``S_o (..., 3, 3)`` the shape operators
    of finger and object surface at the contact (each with respect to its own outward normal, symmetric,
    acting on the tangent plane), ``n (..., 3)`` the finger's outward normal, ``(v, w) (..., 3)`` the
    relative twist of the object with respect to the finger at the contact point (``v`` the velocity of the
    object's material point at the contact, tangential while in contact).

    Returns ``(cdot_f, cdot_o)``: the rate of change of the contact location over the finger surface and
    over the object surface, as tangent vectors in the same axes (m/s):
    ``cdot_f = (S_f + S_o)⁺ (w × n + S_o v)``, ``cdot_o = cdot_f − v``, with the least-norm inverse of
    :func:`relative_curvature_pinv` (``rcond``): along a direction without relative curvature (a
    capsule's straight side on a flat object) the contact gets no rolling rate instead of an infinite one.
    """
    n = _vectors(n, "rolling_rates: n")
    S_f, S_o = _matrices(S_f, "rolling_rates: S_f"), _matrices(S_o, "rolling_rates: S_o")
    v, w = _vectors(v, "rolling_rates: v"), _vectors(w, "rolling_rates: w")
    nn = n[..., :, None] * n[..., None, :]
    P = np.eye(3) - nn
    v_t = np.einsum("...ij,...j->...i", P, v)
    rhs = np.cross(w, n) + np.einsum("...ij,...j->...i", S_o, v_t)
    cf = np.einsum("...ij,...j->...i", relative_curvature_pinv(S_f, S_o, n, rcond), rhs)
    return cf, cf - v_t
