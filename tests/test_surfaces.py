"""Fingertip surfaces: geometry against finite differences and closed forms."""

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.surfaces import (
    Capsule,
    Ellipsoid,
    ImplicitSurface,
    Sphere,
    direction_from_params,
    params_from_direction,
    surface_from_dict,
    tangent_basis,
)

SURFACES = [Sphere(0.012), Ellipsoid([0.008, 0.010, 0.014]), Capsule(0.012, 0.010)]


def _ellipsoid_implicit(ax):
    e = Ellipsoid(ax)
    return ImplicitSurface(e.phi, e.grad, e.hess, size=e.size, name="user-ellipsoid")


ALL = SURFACES + [_ellipsoid_implicit([0.009, 0.011, 0.013])]


def _dirs(k=40, seed=0):
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(k, 3))
    s = np.concatenate([s, [[0, 0, 1.0], [1e-7, 0, 1], [0, 0, -1]]])
    return s / np.linalg.norm(s, axis=-1, keepdims=True)


@pytest.mark.parametrize("surf", ALL, ids=repr)
def test_points_lie_on_surface_and_inverse_map(surf):
    s = _dirs()
    p = surf.point(s)
    assert np.abs(surf.phi(p)).max() < 1e-12
    np.testing.assert_allclose(surf.direction_of(p), s, atol=1e-12)
    u = np.array([[0.3, 0.7], [-2.0, 2.5], [1.0, 1e-3]])
    np.testing.assert_allclose(surf.params(surf.point_u(u)), u, atol=1e-10)


@pytest.mark.parametrize("surf", ALL, ids=repr)
def test_normal_and_point_jacobian_against_finite_differences(surf):
    s = _dirs(20, 1)
    p = surf.point(s)
    n = surf.normal(p)
    E = tangent_basis(s)
    J = surf.point_jacobian(s) @ E
    h = 1e-7
    for a in range(2):
        sp = s + h * E[..., a]
        sm = s - h * E[..., a]
        sp /= np.linalg.norm(sp, axis=-1, keepdims=True)
        sm /= np.linalg.norm(sm, axis=-1, keepdims=True)
        fd = (surf.point(sp) - surf.point(sm)) / (2 * h)
        np.testing.assert_allclose(J[..., a], fd, atol=1e-8 * surf.size / h * h + 1e-9)
        # the normal is orthogonal to the surface's tangent vectors
        assert np.abs(np.sum(n * fd, axis=-1)).max() < 1e-7
        # shape operator: dn = S dp
        fdn = (surf.normal(surf.point(sp)) - surf.normal(surf.point(sm))) / (2 * h)
        if isinstance(surf, Capsule):
            keep = np.abs(np.abs(p[:, 2]) - surf.half_length) > 1e-4  # curvature jumps at the seam
        else:
            keep = slice(None)
        np.testing.assert_allclose(
            np.einsum("kij,kj->ki", surf.shape_operator(p), J[..., a])[keep], fdn[keep], atol=1e-5
        )


@pytest.mark.parametrize("surf", ALL, ids=repr)
def test_gauss_frame_metric_curvature_in_chart(surf):
    u = np.array([[0.2, 0.6], [2.0, 1.4], [-1.0, 2.6], [0.0, np.deg2rad(60)]])
    F = surf.gauss_frame(u)
    np.testing.assert_allclose(F @ np.swapaxes(F, -1, -2), np.broadcast_to(np.eye(3), F.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-12)
    np.testing.assert_allclose(F[..., 2], surf.normal(surf.point_u(u)), atol=1e-12)
    h = 1e-6
    M = surf.metric(u)
    K = surf.curvature(u)
    for k in range(2):
        du = np.zeros(2)
        du[k] = h
        fd = (surf.point_u(u + du) - surf.point_u(u - du)) / (2 * h)
        np.testing.assert_allclose(np.einsum("kia,ki->ka", F[..., :2], fd), M[..., k], atol=1e-9)
        fdn = (surf.normal(surf.point_u(u + du)) - surf.normal(surf.point_u(u - du))) / (2 * h)
        # dn/du_k = [x y] K M[:, k]
        pred = np.einsum("kia,kab,kb->ki", F[..., :2], K, M[..., k])
        np.testing.assert_allclose(pred, fdn, atol=1e-6)
    np.testing.assert_allclose(K, np.swapaxes(K, -1, -2), atol=1e-9)
    assert np.all(np.linalg.eigvalsh(K) > -1e-9)  # convex


def test_sphere_closed_forms():
    r = 0.012
    sp = Sphere(r)
    u = np.array([[0.4, 0.9], [-1.2, 2.0]])
    np.testing.assert_allclose(sp.metric(u), [np.diag([r * np.sin(v[1]), -r]) for v in u], atol=1e-15)
    np.testing.assert_allclose(sp.curvature(u), np.broadcast_to(np.eye(2) / r, (2, 2, 2)), atol=1e-9)
    np.testing.assert_allclose(sp.torsion(u), [[np.cos(v[1]) / np.sin(v[1]) / r, 0] for v in u], rtol=1e-6, atol=1e-6)
    # the paper's chart: longitude 0 on +x, colatitude 0 at the apex +z
    np.testing.assert_allclose(sp.point_u([0.0, 0.0]), [0, 0, r], atol=1e-15)
    np.testing.assert_allclose(sp.point_u([0.0, np.pi / 2]), [r, 0, 0], atol=1e-15)


def test_capsule_geometry():
    c = Capsule(0.01, 0.02)
    np.testing.assert_allclose(c.point(np.array([0, 0, 1.0])), [0, 0, 0.03])
    np.testing.assert_allclose(c.point(np.array([1.0, 0, 0])), [0.01, 0, 0])
    K = c.curvature(np.array([0.0, np.pi / 2]))  # on the cylinder: curvature 1/r around, 0 along the axis
    np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(K)), [0, 100], atol=1e-6)


def test_chart_helpers_round_trip():
    s = _dirs(30, 3)
    np.testing.assert_allclose(direction_from_params(params_from_direction(s)), s, atol=1e-12)
    E = tangent_basis(s)
    np.testing.assert_allclose(np.einsum("kia,ki->ka", E, s), 0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("kia,kib->kab", E, E), np.broadcast_to(np.eye(2), (len(s), 2, 2)), atol=1e-12)


def test_support_direction_finds_facing_point():
    for surf in ALL:
        n = _dirs(10, 5)
        s = surf.support_direction(n)
        got = surf.normal(surf.point(s))
        tol = 1e-6 if not isinstance(surf, Capsule) else 1e-9
        assert np.abs(got - n).max() < max(tol, 1e-6), surf


def test_scaled_and_bad_input():
    for surf in SURFACES:
        big = surf.scaled(1000.0)
        s = _dirs(5, 2)
        np.testing.assert_allclose(big.point(s), 1000 * surf.point(s), rtol=1e-12)
    with pytest.raises(InputError, match="radius"):
        Sphere(0.0)
    with pytest.raises(InputError, match="semi_axes"):
        Ellipsoid([0.01, -0.01, 0.01])
    with pytest.raises(InputError, match="semi_axes"):
        Ellipsoid([0.01, 0.01])
    with pytest.raises(InputError, match="half_length"):
        Capsule(0.01, -1)
    with pytest.raises(InputError, match="unknown surface type"):
        surface_from_dict({"type": "torus"})
    with pytest.raises(InputError, match="needs radius"):
        surface_from_dict({"type": "sphere"})
    with pytest.raises(InputError, match="unknown key"):
        surface_from_dict({"type": "sphere", "radius": 0.01, "colour": 1})
    with pytest.raises(InputError, match="origin"):
        ImplicitSurface(lambda p: np.ones(np.shape(p)[:-1]), lambda p: p, lambda p: p, size=0.01)
