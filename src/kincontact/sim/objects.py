"""Grasped objects for the simulator: geometry in the object's own frame (metres).

An object is a convex body described in *object coordinates*; its pose in the world is ``(R_world_obj,
p_world_obj)`` (``docs/conventions.md``). For a point ``p`` on its surface an object gives the outward
unit normal, the shape operator ``S = dn/dp`` (3x3, symmetric, acting on the tangent plane; zero on flat
faces) and, for a direction ``n``, the surface point whose outward normal is ``n``
(:meth:`GraspObject.point_with_normal`). For a fingertip touching the object with tip normal ``n_tip``
(world), the object contact point is ``point_with_normal(R_world_objᵀ (−n_tip))``.

Smooth patches. The simulator keeps each contact on one *patch* of the surface: the whole surface for
the smooth :class:`SphereObject` and :class:`EllipsoidObject`, one face for :class:`BoxObject`. Patches
are numbered (``patch_of``); ``project(p, patch)`` maps a nearby point onto that patch's surface (radially
for the smooth objects, orthogonally onto the face plane for the box) and ``check_patch`` raises a
:class:`ContactLeftFaceError` when a point has left its patch (a box contact reaching an edge).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .._linalg import normalize as _normalize
from .._validate import as_array, positive
from ..errors import InputError, KinContactError
from ..surfaces import Ellipsoid, Sphere

__all__ = ["GraspObject", "SphereObject", "EllipsoidObject", "BoxObject", "ContactLeftFaceError"]


class ContactLeftFaceError(KinContactError):
    """A contact on a flat face of a box reached the face's border (edges and corners are not modelled)."""



class GraspObject(ABC):
    """A convex grasped object in its own coordinates (m). Methods are vectorised over leading axes."""

    #: characteristic length (m)
    size: float

    @abstractmethod
    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance ``(…)`` of points ``p (…, 3)`` from the surface (> 0 outside); exact for the
        sphere and for a box near a face, first order (``φ / |∇φ|``) for the ellipsoid."""

    @abstractmethod
    def normal(self, p: np.ndarray, patch=None) -> np.ndarray:
        """Outward unit normal ``(…, 3)`` at surface points ``p (…, 3)`` (of ``patch`` if given)."""

    @abstractmethod
    def shape_operator(self, p: np.ndarray, patch=None) -> np.ndarray:
        """Shape operator ``S = dn/dp (…, 3, 3)`` at surface points ``p`` (zero on flat faces)."""

    @abstractmethod
    def point_with_normal(self, n: np.ndarray, near: np.ndarray | None = None) -> np.ndarray:
        """The surface point ``(…, 3)`` whose outward normal is the unit vector ``n (…, 3)``.

        Unique for strictly convex objects (``near`` ignored). For a box the face is the one whose normal
        is closest to ``n`` and the point is ``near`` projected onto that face (clipped to it), the face
        centre if ``near`` is omitted.
        """

    def patch_of(self, p: np.ndarray) -> np.ndarray:
        """Patch index ``(…)`` (int) of surface points ``p``; 0 for smooth objects."""
        return np.zeros(np.shape(p)[:-1], dtype=int)

    @abstractmethod
    def project(self, p: np.ndarray, patch=None) -> np.ndarray:
        """A point of the surface (of ``patch``) near ``p (…, 3)``, the identity on that surface."""

    def check_patch(self, p: np.ndarray, patch=None, where: str = "contact") -> None:
        """Raise :class:`ContactLeftFaceError` if a point has left its patch (never for smooth objects)."""

    def describe(self) -> dict:
        """A plain description."""
        return {"type": type(self).__name__}


class _SmoothObject(GraspObject):
    """An object whose surface is a kincontact :class:`~kincontact.surfaces.Surface` (centred at the origin)."""

    _surface: Sphere | Ellipsoid

    def normal(self, p, patch=None):
        return self._surface.normal(p)

    def shape_operator(self, p, patch=None):
        return self._surface.shape_operator(p)

    def project(self, p, patch=None):
        return self._surface.project(p)

    def point_with_normal(self, n, near=None):
        n = _normalize(n)
        return self._surface.point(self._surface.support_direction(n))


class SphereObject(_SmoothObject):
    """A sphere of ``radius`` (m) centred at the object origin."""

    def __init__(self, radius: float):
        self.radius = positive(radius, "sphere object radius")
        self._surface = Sphere(self.radius)
        self.size = self.radius

    def signed_distance(self, p):
        return np.linalg.norm(np.asarray(p, dtype=float), axis=-1) - self.radius

    def point_with_normal(self, n, near=None):
        return self.radius * _normalize(n)

    def describe(self):
        return {"type": "sphere", "radius": self.radius}

    def __repr__(self):
        return f"SphereObject(radius={self.radius:g})"


class EllipsoidObject(_SmoothObject):
    """An ellipsoid with ``semi_axes (a, b, c)`` (m) along the object x, y, z axes, centred at the origin."""

    def __init__(self, semi_axes):
        self._surface = Ellipsoid(semi_axes)
        self.semi_axes = self._surface.semi_axes
        self.size = self._surface.size

    def signed_distance(self, p):
        p = np.asarray(p, dtype=float)
        return self._surface.phi(p) / np.linalg.norm(self._surface.grad(p), axis=-1)

    def point_with_normal(self, n, near=None):
        n = _normalize(n)
        a2n = n * self.semi_axes**2
        return a2n / np.linalg.norm(n * self.semi_axes, axis=-1, keepdims=True)

    def describe(self):
        return {"type": "ellipsoid", "semi_axes": [float(a) for a in self.semi_axes]}

    def __repr__(self):
        return f"EllipsoidObject(semi_axes={tuple(float(a) for a in self.semi_axes)})"


class BoxObject(GraspObject):
    """A box with ``half_extents (hx, hy, hz)`` (m) along the object axes, centred at the origin.

    Faces (patches) are numbered ``0..5`` = ``+x, -x, +y, -y, +z, -z``. A contact on a face has the face
    normal and zero object curvature (shape operator 0). Edges and corners are not modelled: a contact
    that would leave its face raises :class:`ContactLeftFaceError` (the simulator checks after every
    step), and :meth:`point_with_normal` snaps a direction to the nearest face normal.
    """

    FACE_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")

    def __init__(self, half_extents):
        h = as_array(half_extents, "box half_extents", (3,))
        for k, a in enumerate(h):
            positive(a, f"box half_extents[{k}]")
        self.half_extents = h
        self.size = float(np.cbrt(np.prod(h)))
        self._normals = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)

    @staticmethod
    def _axis_sign(patch):
        patch = np.asarray(patch, dtype=int)
        return patch // 2, 1.0 - 2.0 * (patch % 2)

    def face_normal(self, patch) -> np.ndarray:
        """Outward normal ``(…, 3)`` of face(s) ``patch``."""
        return self._normals[np.asarray(patch, dtype=int)]

    def patch_of(self, p):
        p = np.asarray(p, dtype=float)
        rel = np.abs(p) / self.half_extents
        ax = np.argmax(rel, axis=-1)
        sgn = np.take_along_axis(p, ax[..., None], axis=-1)[..., 0]
        return 2 * ax + (sgn < 0).astype(int)

    def signed_distance(self, p):
        p = np.asarray(p, dtype=float)
        q = np.abs(p) - self.half_extents
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(np.max(q, axis=-1), 0.0)
        return outside + inside

    def normal(self, p, patch=None):
        if patch is None:
            patch = self.patch_of(p)
        return np.broadcast_to(self.face_normal(patch), np.shape(p)).copy()

    def shape_operator(self, p, patch=None):
        return np.zeros(np.shape(p)[:-1] + (3, 3))

    def project(self, p, patch=None):
        p = np.array(p, dtype=float)
        if patch is None:
            patch = self.patch_of(p)
        ax, sg = self._axis_sign(patch)
        on_axis = np.arange(3) == np.asarray(ax)[..., None]
        return np.where(on_axis, (sg * self.half_extents[ax])[..., None], p)

    def point_with_normal(self, n, near=None):
        n = _normalize(n)
        patch = np.argmax(np.einsum("...i,ki->...k", n, self._normals), axis=-1)
        base = np.zeros(n.shape) if near is None else np.broadcast_to(np.asarray(near, dtype=float), n.shape)
        p = np.clip(base, -self.half_extents, self.half_extents)
        return self.project(p, patch)

    def face_coordinates(self, p, patch) -> np.ndarray:
        """Position ``(…, 2)`` of ``p`` in its face relative to the face centre (the two in-face axes, m)."""
        p = np.asarray(p, dtype=float)
        ax, _ = self._axis_sign(patch)
        other = np.array([[1, 2], [0, 2], [0, 1]])[ax]
        return np.take_along_axis(p, other, axis=-1)

    def check_patch(self, p, patch=None, where="contact"):
        p = np.asarray(p, dtype=float)
        if patch is None:
            patch = self.patch_of(p)
        patch = np.broadcast_to(np.asarray(patch, dtype=int), p.shape[:-1])
        ax = patch // 2
        other = np.array([[1, 2], [0, 2], [0, 1]])[ax]
        fc = np.take_along_axis(p, other, axis=-1)
        lim = self.half_extents[other]
        bad = np.any(np.abs(fc) > lim, axis=-1)
        if np.any(bad):
            i = tuple(int(k) for k in np.argwhere(bad)[0])
            raise ContactLeftFaceError(
                f"{where}: the contact left face {self.FACE_NAMES[int(patch[i])]} of the box "
                f"(in-face position {np.round(fc[i] * 1e3, 3).tolist()} mm, half-extents {np.round(lim[i] * 1e3, 3).tolist()} mm); "
                "edges and corners are not modelled: use a larger box, a smaller or shorter object motion"
            )

    def describe(self):
        return {"type": "box", "half_extents": [float(a) for a in self.half_extents]}

    def __repr__(self):
        return f"BoxObject(half_extents={tuple(float(a) for a in self.half_extents)})"


def check_object(obj) -> GraspObject:
    """Return ``obj`` if it is a :class:`GraspObject`, else raise :class:`InputError`."""
    if not isinstance(obj, GraspObject):
        raise InputError(
            f"object: expected a kincontact.sim.objects object (SphereObject, EllipsoidObject, BoxObject), got {type(obj).__name__}"
        )
    return obj
