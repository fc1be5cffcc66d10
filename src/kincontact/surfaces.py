"""Fingertip (and object) surfaces: point, normal, Gauss frame, metric, curvature, inverse map.

All quantities are in the coordinates of the body that carries the surface (the tip frame for
fingertips), in metres. Surfaces are smooth, closed, convex and contain the origin of that frame. Two
descriptions of a point on a surface are used (see ``docs/conventions.md``):

* the unit **ray direction** ``s`` from the origin through the point (pole-free; used internally),
  ``p = f(s) = ρ(s) s``;
* the **chart** ``u = (u1, u2)`` = (longitude, colatitude) of ``s`` (reported; the paper's sphere chart).

Every method is vectorised over leading axes: ``s`` and ``p`` are ``(..., 3)``, ``u`` is ``(..., 2)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable

import numpy as np

from ._linalg import EYE2, EYE3
from ._linalg import normalize as _normalize
from ._validate import as_array, positive
from .errors import InputError

__all__ = [
    "Surface",
    "Sphere",
    "Ellipsoid",
    "Capsule",
    "ImplicitSurface",
    "direction_from_params",
    "params_from_direction",
    "tangent_basis",
    "fibonacci_directions",
]

_EPS = 1e-12



def direction_from_params(u: np.ndarray) -> np.ndarray:
    """Unit ray direction ``s (..., 3)`` for chart parameters ``u = (longitude, colatitude) (..., 2)``, rad."""
    u = np.asarray(u, dtype=float)
    lon, col = u[..., 0], u[..., 1]
    sc = np.sin(col)
    return np.stack([sc * np.cos(lon), sc * np.sin(lon), np.cos(col)], axis=-1)


def params_from_direction(s: np.ndarray) -> np.ndarray:
    """Chart parameters ``u = (longitude, colatitude) (..., 2)`` of directions ``s (..., 3)`` (any norm)."""
    s = np.asarray(s, dtype=float)
    lon = np.arctan2(s[..., 1], s[..., 0])
    col = np.arctan2(np.hypot(s[..., 0], s[..., 1]), s[..., 2])
    return np.stack([lon, col], axis=-1)


def tangent_basis(s: np.ndarray) -> np.ndarray:
    """An orthonormal basis ``(..., 3, 2)`` of the plane orthogonal to unit vectors ``s (..., 3)``.

    Smooth in a neighbourhood of every ``s`` (it switches reference axis only far from it); used for
    steps on the unit sphere, never reported.
    """
    from ._linalg import cross

    s = np.asarray(s, dtype=float)
    # reference axis: x unless s is close to it, then y (switches only where |s_x| = 0.8)
    ref = np.zeros_like(s)
    use_y = np.abs(s[..., 0]) > 0.8
    ref[..., 0] = ~use_y
    ref[..., 1] = use_y
    e1 = cross(s, ref)
    e1 = e1 / np.sqrt(np.sum(e1 * e1, axis=-1, keepdims=True))
    e2 = cross(s, e1)
    out = np.empty(s.shape + (2,))
    out[..., 0] = e1
    out[..., 1] = e2
    return out


class Surface(ABC):
    """A smooth closed convex surface containing the origin of its body frame (metres).

    Subclasses give an implicit description ``φ(p) = 0`` (``φ < 0`` inside) with its gradient and
    Hessian and the radial map ``ρ(s)``; everything else follows here.
    """

    #: characteristic length in metres (the default weight ``L`` of linear against angular velocity)
    size: float

    # ---- implicit description -------------------------------------------------------------
    @abstractmethod
    def phi(self, p: np.ndarray) -> np.ndarray:
        """Implicit function at points ``p (..., 3)``: negative inside, zero on the surface."""

    @abstractmethod
    def grad(self, p: np.ndarray) -> np.ndarray:
        """Gradient of ``phi`` at ``p (..., 3)``, ``(..., 3)``."""

    @abstractmethod
    def hess(self, p: np.ndarray) -> np.ndarray:
        """Hessian of ``phi`` at ``p (..., 3)``, ``(..., 3, 3)``."""

    @abstractmethod
    def radial(self, s: np.ndarray) -> np.ndarray:
        """Distance ``ρ(s) (...)`` from the origin to the surface along unit directions ``s (..., 3)``."""

    @abstractmethod
    def scaled(self, factor: float) -> "Surface":
        """The same surface with every length multiplied by ``factor``."""

    # ---- ray-direction description ----------------------------------------------------------
    def point(self, s: np.ndarray) -> np.ndarray:
        """Surface point ``(..., 3)`` on the ray along unit direction ``s (..., 3)``."""
        return self.radial(s)[..., None] * s

    def normal(self, p: np.ndarray) -> np.ndarray:
        """Outward unit normal ``(..., 3)`` at surface points ``p (..., 3)``."""
        return _normalize(self.grad(p))

    def point_jacobian(self, s: np.ndarray) -> np.ndarray:
        """``df/ds (..., 3, 3)`` of ``f(s) = ρ(s) s``, valid for tangent variations ``ds ⟂ s``."""
        p = self.point(s)
        g = self.grad(p)
        rho = self.radial(s)
        gs = np.einsum("...i,...i->...", g, s)
        eye = np.broadcast_to(EYE3, p.shape[:-1] + (3, 3))
        return rho[..., None, None] * (eye - s[..., :, None] * g[..., None, :] / gs[..., None, None])

    def shape_operator(self, p: np.ndarray) -> np.ndarray:
        """Shape operator ``S = dn/dp (..., 3, 3)`` at surface points ``p``, symmetric, acting on the tangent plane.

        Positive semidefinite for convex surfaces; the principal curvatures are its non-zero eigenvalues.
        """
        g = self.grad(p)
        gn = np.linalg.norm(g, axis=-1)
        n = g / gn[..., None]
        P = EYE3 - n[..., :, None] * n[..., None, :]
        return P @ self.hess(p) @ P / gn[..., None, None]

    def direction_of(self, p: np.ndarray) -> np.ndarray:
        """Unit ray direction ``s`` of points ``p (..., 3)`` (the inverse of :meth:`point`)."""
        p = np.asarray(p, dtype=float)
        nrm = np.linalg.norm(p, axis=-1, keepdims=True)
        if np.any(nrm < _EPS):
            raise InputError("direction_of: a point coincides with the surface's origin")
        return p / nrm

    def project(self, p: np.ndarray) -> np.ndarray:
        """Radial projection of points ``p (..., 3)`` onto the surface."""
        return self.point(self.direction_of(p))

    def support_direction(self, n: np.ndarray) -> np.ndarray:
        """Ray direction ``s`` of a surface point whose outward normal is closest to the unit vector ``n``.

        Used to seed the identification ("the tip point facing a given direction"). Exact for the
        strictly convex built-in surfaces' closed forms, a few Newton steps otherwise.
        """
        n = _normalize(np.asarray(n, dtype=float))
        s = n.copy()
        for _ in range(30):  # Gauss-Newton on the sphere of directions: normal(point(s)) = n
            p = self.point(s)
            E = tangent_basis(s)
            D = self.shape_operator(p) @ self.point_jacobian(s) @ E  # d normal / d tangent step
            r = n - self.normal(p)
            DtD = np.swapaxes(D, -1, -2) @ D + 1e-12 * EYE2 / max(self.size, _EPS) ** 2
            step = np.linalg.solve(DtD, (np.swapaxes(D, -1, -2) @ r[..., None]))[..., 0]
            nrm = np.linalg.norm(step, axis=-1, keepdims=True)
            step = step * np.minimum(1.0, 0.5 / np.maximum(nrm, _EPS))
            s = _normalize(s + np.einsum("...ia,...a->...i", E, step))
            if np.max(np.abs(r)) < 1e-13:
                break
        return s

    # ---- chart description ----------------------------------------------------------------
    def point_u(self, u: np.ndarray) -> np.ndarray:
        """Surface point ``(..., 3)`` at chart parameters ``u (..., 2)`` (longitude, colatitude; rad)."""
        return self.point(direction_from_params(u))

    def params(self, p: np.ndarray) -> np.ndarray:
        """Chart parameters ``u (..., 2)`` of surface points ``p (..., 3)`` (the inverse map)."""
        return params_from_direction(self.direction_of(p))

    def _chart_derivs(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``∂f/∂u1, ∂f/∂u2`` at ``u``, each ``(..., 3)``."""
        u = np.asarray(u, dtype=float)
        lon, col = u[..., 0], u[..., 1]
        s = direction_from_params(u)
        ds1 = np.stack([-np.sin(col) * np.sin(lon), np.sin(col) * np.cos(lon), np.zeros_like(lon)], axis=-1)
        ds2 = np.stack([np.cos(col) * np.cos(lon), np.cos(col) * np.sin(lon), -np.sin(col)], axis=-1)
        J = self.point_jacobian(s)
        return np.einsum("...ij,...j->...i", J, ds1), np.einsum("...ij,...j->...i", J, ds2)

    def gauss_frame(self, u: np.ndarray) -> np.ndarray:
        """Gauss (contact) frame at ``u``: rotation ``(..., 3, 3)`` whose columns are x, y, z in body coordinates.

        ``x = ∂f/∂u1 / |∂f/∂u1|``, ``z`` = outward normal, ``y = z × x``. Undefined at the apex (u2 = 0, π).
        """
        f1, _ = self._chart_derivs(u)
        z = self.normal(self.point_u(u))
        x = _normalize(f1 - np.einsum("...i,...i->...", f1, z)[..., None] * z)
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=-1)

    def metric(self, u: np.ndarray) -> np.ndarray:
        """Montana's metric ``M = [x y]^T [∂f/∂u1 ∂f/∂u2] (..., 2, 2)`` in metres per radian."""
        f1, f2 = self._chart_derivs(u)
        F = self.gauss_frame(u)[..., :, :2]
        return np.einsum("...ia,...ib->...ab", F, np.stack([f1, f2], axis=-1))

    def curvature(self, u: np.ndarray) -> np.ndarray:
        """Montana's curvature ``K = [x y]^T S [x y] (..., 2, 2)`` in 1/m, symmetric."""
        F = self.gauss_frame(u)[..., :, :2]
        S = self.shape_operator(self.point_u(u))
        return np.einsum("...ia,...ij,...jb->...ab", F, S, F)

    def torsion(self, u: np.ndarray, h: float = 1e-6) -> np.ndarray:
        """Montana's torsion ``T = y^T [∂x/∂u1 ∂x/∂u2] M^{-1} (..., 2)`` in 1/m (central differences of the frame)."""
        u = np.asarray(u, dtype=float)
        F = self.gauss_frame(u)
        dx = []
        for k in range(2):
            du = np.zeros(2)
            du[k] = h
            dx.append((self.gauss_frame(u + du)[..., :, 0] - self.gauss_frame(u - du)[..., :, 0]) / (2 * h))
        row = np.stack([np.einsum("...i,...i->...", F[..., :, 1], d) for d in dx], axis=-1)
        return np.einsum("...a,...ab->...b", row, np.linalg.inv(self.metric(u)))

    def describe(self) -> dict:
        """A plain description (as in a scene file)."""
        return {"type": type(self).__name__.lower()}


class Sphere(Surface):
    """Sphere of ``radius`` (m) centred at the body origin."""

    def __init__(self, radius: float):
        self.radius = positive(radius, "sphere radius")
        self.size = self.radius

    def phi(self, p):
        return np.linalg.norm(p, axis=-1) - self.radius

    def grad(self, p):
        return _normalize(np.asarray(p, dtype=float))

    def hess(self, p):
        p = np.asarray(p, dtype=float)
        r = np.linalg.norm(p, axis=-1)
        n = p / r[..., None]
        return (EYE3 - n[..., :, None] * n[..., None, :]) / r[..., None, None]

    def radial(self, s):
        return np.full(np.shape(s)[:-1], self.radius)

    def support_direction(self, n):
        return _normalize(np.asarray(n, dtype=float))

    # closed forms (the generic ones give the same; these are lean for the solver's hot path)
    def point(self, s):
        return self.radius * np.asarray(s, dtype=float)

    def normal(self, p):
        return np.asarray(p, dtype=float) / self.radius

    def point_jacobian(self, s):
        s = np.asarray(s, dtype=float)
        return np.broadcast_to(self.radius * EYE3, s.shape[:-1] + (3, 3))

    def shape_operator(self, p):
        n = np.asarray(p, dtype=float) / self.radius
        return (EYE3 - n[..., :, None] * n[..., None, :]) / self.radius

    def scaled(self, factor):
        return Sphere(self.radius * factor)

    def describe(self):
        return {"type": "sphere", "radius": self.radius}

    def __repr__(self):
        return f"Sphere(radius={self.radius:g})"


class Ellipsoid(Surface):
    """Ellipsoid with ``semi_axes = (a, b, c)`` (m) along the body x, y, z axes, centred at the origin."""

    def __init__(self, semi_axes):
        ax = as_array(semi_axes, "ellipsoid semi_axes", (3,))
        for k, a in enumerate(ax):
            positive(a, f"ellipsoid semi_axes[{k}]")
        self.semi_axes = ax
        self._inv = 1.0 / ax
        self.size = float(np.cbrt(np.prod(ax)))

    def phi(self, p):
        return np.linalg.norm(np.asarray(p) * self._inv, axis=-1) - 1.0

    def grad(self, p):
        y = np.asarray(p) * self._inv
        return y / np.linalg.norm(y, axis=-1, keepdims=True) * self._inv

    def hess(self, p):
        y = np.asarray(p) * self._inv
        r = np.linalg.norm(y, axis=-1)
        yh = y / r[..., None]
        H = (EYE3 - yh[..., :, None] * yh[..., None, :]) / r[..., None, None]
        return H * self._inv[:, None] * self._inv[None, :]

    def radial(self, s):
        return 1.0 / np.linalg.norm(np.asarray(s) * self._inv, axis=-1)

    def support_direction(self, n):
        # the point with normal n is A^2 n / |A n|; its ray direction is A^2 n normalised
        return _normalize(np.asarray(n, dtype=float) * self.semi_axes**2)

    def scaled(self, factor):
        return Ellipsoid(self.semi_axes * factor)

    def describe(self):
        return {"type": "ellipsoid", "semi_axes": [float(a) for a in self.semi_axes]}

    def __repr__(self):
        return f"Ellipsoid(semi_axes={tuple(float(a) for a in self.semi_axes)})"


class Capsule(Surface):
    """Capsule: cylinder of ``radius`` along z from ``-half_length`` to ``+half_length``, closed by hemispheres (m).

    The apex (colatitude 0) is at ``z = half_length + radius``. The surface is C1: its curvature jumps
    where the cylinder meets a hemisphere.
    """

    def __init__(self, radius: float, half_length: float):
        self.radius = positive(radius, "capsule radius")
        hl = half_length
        if isinstance(hl, (str, bytes, bool)) or not isinstance(hl, (int, float, np.integer, np.floating)) or not np.isfinite(hl) or hl < 0:
            raise InputError(f"capsule half_length: expected a number >= 0, got {half_length!r}")
        hl = float(hl)
        self.half_length = hl
        self.size = self.radius

    def _axis_point(self, p):
        p = np.asarray(p, dtype=float)
        q = np.zeros_like(p)
        q[..., 2] = np.clip(p[..., 2], -self.half_length, self.half_length)
        return q

    def phi(self, p):
        return np.linalg.norm(np.asarray(p) - self._axis_point(p), axis=-1) - self.radius

    def grad(self, p):
        return _normalize(np.asarray(p, dtype=float) - self._axis_point(p))

    def hess(self, p):
        p = np.asarray(p, dtype=float)
        d = p - self._axis_point(p)
        r = np.linalg.norm(d, axis=-1)
        n = d / r[..., None]
        H = EYE3 - n[..., :, None] * n[..., None, :]
        on_cyl = np.abs(p[..., 2]) < self.half_length
        H = H - on_cyl[..., None, None] * np.array([[0, 0, 0], [0, 0, 0], [0, 0, 1.0]])
        return H / r[..., None, None]

    def radial(self, s):
        s = np.asarray(s, dtype=float)
        sxy = np.hypot(s[..., 0], s[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            rho_cyl = np.where(sxy > _EPS, self.radius / np.maximum(sxy, _EPS), np.inf)
        c = np.sign(s[..., 2]) * self.half_length  # centre of the hemisphere the ray may hit
        sc = s[..., 2] * c
        rho_cap = sc + np.sqrt(np.maximum(sc**2 - self.half_length**2 + self.radius**2, 0.0))
        hits_cyl = np.abs(rho_cyl * s[..., 2]) <= self.half_length
        return np.where(hits_cyl, rho_cyl, rho_cap)

    def support_direction(self, n):
        n = _normalize(np.asarray(n, dtype=float))
        # a point with normal n: on a hemisphere if n_z != 0, else the cylinder's middle
        p = self.radius * n
        p[..., 2] += np.sign(n[..., 2]) * self.half_length
        return _normalize(p)

    def scaled(self, factor):
        return Capsule(self.radius * factor, self.half_length * factor)

    def describe(self):
        return {"type": "capsule", "radius": self.radius, "half_length": self.half_length}

    def __repr__(self):
        return f"Capsule(radius={self.radius:g}, half_length={self.half_length:g})"


class ImplicitSurface(Surface):
    """A user's smooth convex surface ``{p : phi(p) = 0}`` (``phi < 0`` inside, the origin inside).

    ``phi``, ``grad`` and ``hess`` are vectorised callables on ``(..., 3)`` points returning ``(...)``,
    ``(..., 3)`` and ``(..., 3, 3)``. ``size`` is its characteristic length in metres (e.g. the mean
    radius); ``max_radius`` bounds the distance of the surface from the origin.
    """

    def __init__(
        self,
        phi: Callable[[np.ndarray], np.ndarray],
        grad: Callable[[np.ndarray], np.ndarray],
        hess: Callable[[np.ndarray], np.ndarray],
        size: float,
        max_radius: float | None = None,
        name: str = "implicit",
    ):
        self._phi, self._grad, self._hess = phi, grad, hess
        self.size = positive(size, "implicit surface size")
        self.max_radius = positive(max_radius if max_radius is not None else 10 * self.size, "max_radius")
        self.name = name
        if not float(np.asarray(phi(np.zeros(3)))) < 0.0:
            raise InputError(f"implicit surface {name!r}: phi(origin) must be negative (origin inside)")

    def phi(self, p):
        return np.asarray(self._phi(np.asarray(p, dtype=float)), dtype=float)

    def grad(self, p):
        return np.asarray(self._grad(np.asarray(p, dtype=float)), dtype=float)

    def hess(self, p):
        return np.asarray(self._hess(np.asarray(p, dtype=float)), dtype=float)

    def radial(self, s):
        s = np.asarray(s, dtype=float)
        lo = np.zeros(s.shape[:-1])
        hi = np.full(s.shape[:-1], self.max_radius)
        if np.any(self.phi(hi[..., None] * s) <= 0):
            raise InputError(f"implicit surface {self.name!r}: surface not closed within max_radius")
        rho = np.full(s.shape[:-1], self.size)
        for _ in range(60):  # safeguarded Newton along the ray
            f = self.phi(rho[..., None] * s)
            lo = np.where(f < 0, rho, lo)
            hi = np.where(f > 0, rho, hi)
            d = np.einsum("...i,...i->...", self.grad(rho[..., None] * s), s)
            step = rho - f / np.where(np.abs(d) > _EPS, d, _EPS)
            bad = (step <= lo) | (step >= hi) | ~np.isfinite(step)
            new = np.where(bad, 0.5 * (lo + hi), step)
            if np.max(np.abs(new - rho)) < 1e-15 * self.max_radius:
                rho = new
                break
            rho = new
        return rho

    def scaled(self, factor):
        f = float(factor)
        return ImplicitSurface(
            lambda p: self._phi(p / f),
            lambda p: self._grad(p / f) / f,
            lambda p: self._hess(p / f) / f**2,
            self.size * f,
            self.max_radius * f,
            self.name,
        )

    def describe(self):
        return {"type": "implicit", "name": self.name}

    def __repr__(self):
        return f"ImplicitSurface({self.name!r}, size={self.size:g})"


def surface_from_dict(d: dict, where: str = "surface") -> Surface:
    """Build a surface from a scene-file table such as ``{type = "sphere", radius = 0.012}``."""
    if not isinstance(d, dict) or "type" not in d:
        raise InputError(f"{where}: expected a table with a 'type' key, got {d!r}")
    kind = str(d["type"]).lower()
    keys = set(d) - {"type"}

    def need(*names):
        missing = [k for k in names if k not in d]
        extra = keys - set(names)
        if missing:
            raise InputError(f"{where}: {kind} needs {', '.join(missing)}")
        if extra:
            raise InputError(f"{where}: unknown key(s) for {kind}: {', '.join(sorted(extra))}")

    try:
        if kind == "sphere":
            need("radius")
            return Sphere(d["radius"])
        if kind == "ellipsoid":
            need("semi_axes")
            return Ellipsoid(d["semi_axes"])
        if kind == "capsule":
            need("radius", "half_length")
            return Capsule(d["radius"], d["half_length"])
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    raise InputError(f"{where}: unknown surface type {d['type']!r} (expected sphere, ellipsoid or capsule)")


def fibonacci_directions(k: int) -> np.ndarray:
    """``k`` unit directions ``(k, 3)`` spread evenly over the sphere (a Fibonacci lattice)."""
    i = np.arange(k) + 0.5
    z = 1 - 2 * i / k
    phi = np.pi * (1 + 5**0.5) * i
    rr = np.sqrt(1 - z**2)
    return np.stack([rr * np.cos(phi), rr * np.sin(phi), z], axis=-1)
