"""Contact kinematics: adjoint, free bases, Montana's rolling rates."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincontact.contact import (
    CURVATURE_RCOND,
    ContactType,
    adjoint,
    contact_jacobian,
    free_basis,
    relative_curvature_pinv,
    rolling_rates,
    skew,
)
from kincontact.errors import InputError
from kincontact.surfaces import Capsule, Sphere


def test_skew_and_adjoint_map_local_to_world_twists():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 3))
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b))
    R = Rotation.random(random_state=1).as_matrix()
    p = rng.normal(size=3)
    V_local = rng.normal(size=6)  # velocity of the frame origin in frame axes, angular in frame axes
    V_world = adjoint(R, p) @ V_local
    # WORLD twist: the velocity of the material point at the world origin
    v_origin_expected = R @ V_local[:3] + np.cross(R @ V_local[3:], -p)
    np.testing.assert_allclose(V_world[:3], v_origin_expected, atol=1e-12)
    np.testing.assert_allclose(V_world[3:], R @ V_local[3:], atol=1e-12)
    np.testing.assert_allclose(contact_jacobian(R, p), adjoint(R, p))


@pytest.mark.parametrize("ct", list(ContactType))
def test_free_basis_spans_exactly_the_allowed_contact_velocities(ct):
    rng = np.random.default_rng(2)
    sp = Sphere(0.01)
    s = rng.normal(size=3)
    s /= np.linalg.norm(s)
    R_tip = Rotation.random(random_state=3).as_matrix()
    c = sp.point(s)
    F = sp.gauss_frame(sp.params(c))  # contact frame in tip coordinates
    Rc = R_tip @ F
    d = R_tip @ c
    Psi = free_basis(ct, d, R_tip @ sp.normal(c))
    assert Psi.shape[-1] == ct.n_free
    # express the columns (LOCAL_WORLD_ALIGNED at tip origin) in the contact frame (LOCAL at the contact)
    v_c = Rc.T @ (Psi[:3] + np.cross(Psi[3:].T, d).T)
    w_c = Rc.T @ Psi[3:]
    vc = np.vstack([v_c, w_c])
    constrained = {"sliding": [2, 3, 4, 5], "rolling": [0, 1, 2, 5], "rolling_twist": [0, 1, 2]}[ct.value]
    np.testing.assert_allclose(vc[constrained], 0, atol=1e-12)
    assert np.linalg.matrix_rank(vc) == ct.n_free


def test_rolling_rates_sphere_on_plane_closed_form():
    # a finger sphere of radius r touching a plane; object rotates relative to finger about x at the contact
    r = 0.01
    n = np.array([0, 0, 1.0])
    S_f = (np.eye(3) - np.outer(n, n)) / r
    S_o = np.zeros((3, 3))
    w = np.array([0.3, 0, 0])
    cf, co = rolling_rates(S_f, S_o, n, np.zeros(3), w)
    # the tangency point on the sphere moves by r * angle, towards -y for rotation about +x
    np.testing.assert_allclose(cf, [0, -r * 0.3, 0], atol=1e-15)
    np.testing.assert_allclose(co, cf)
    # two equal spheres: the contact moves half as fast over each
    cf2, _ = rolling_rates(S_f, S_f, n, np.zeros(3), w)
    np.testing.assert_allclose(cf2, cf / 2, atol=1e-15)


def test_rolling_rates_against_geometry():
    """Rotate a plane about a tangent axis through the contact; the new tangency point is the prediction."""
    r = 0.012
    sp = Sphere(r)
    n = np.array([0.0, 0.0, 1.0])
    c0 = r * n
    axis = np.array([0.6, 0.8, 0.0])
    for theta in [1e-4, 1e-5]:
        Rt = Rotation.from_rotvec(axis * theta).as_matrix()
        n_obj = Rt @ (-n)  # plane's outward normal after the rotation about the contact
        c1 = sp.point(sp.support_direction(-n_obj))
        pred, _ = rolling_rates(sp.shape_operator(c0), np.zeros((3, 3)), n, np.zeros(3), axis)
        np.testing.assert_allclose((c1 - c0) / theta, pred, atol=r * theta)  # first order in theta


def test_contact_type_parsing():
    assert ContactType.parse("Rolling_Twist") is ContactType.ROLLING_TWIST
    assert ContactType.parse(ContactType.SLIDING) is ContactType.SLIDING
    with pytest.raises(InputError, match="unknown contact type 'welded'"):
        ContactType.parse("welded")
    assert [c.n_constraints for c in ContactType] == [4, 4, 3]


def _tangent_pinv_reference(H, n, rcond):
    """np.linalg.pinv of H restricted to the plane orthogonal to n, with a relative cutoff."""
    P = np.eye(3) - np.outer(n, n)
    lam, V = np.linalg.eigh(P @ (0.5 * (H + H.T)) @ P)
    lam_t = np.where(np.abs(V.T @ n) > 0.5, 0.0, lam)  # the normal direction is not part of the operator
    big = np.abs(lam_t).max()
    inv = np.where((np.abs(lam_t) > rcond * big) & (big > 0), 1.0 / np.where(lam_t == 0, 1, lam_t), 0.0)
    return V @ np.diag(inv) @ V.T


def test_relative_curvature_pinv_matches_reference_and_plain_inverse():
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        P = np.eye(3) - np.outer(n, n)
        A = rng.normal(size=(3, 3))
        H = P @ (A @ A.T + rng.normal() * np.eye(3)) @ P  # symmetric on the tangent plane, any signs
        if rng.uniform() < 0.3:  # make one tangent direction flat
            e = P @ rng.normal(size=3)
            e /= np.linalg.norm(e)
            Q = np.eye(3) - np.outer(e, e)
            H = Q @ H @ Q
        got = relative_curvature_pinv(H, np.zeros((3, 3)), n)
        np.testing.assert_allclose(got, _tangent_pinv_reference(H, n, CURVATURE_RCOND), atol=1e-9 * np.abs(got).max() + 1e-12)
    # both curvatures present: the ordinary inverse on the tangent plane (the former formula)
    S_f = Sphere(0.012).shape_operator(np.array([0, 0, 0.012]))
    S_o = np.diag([30.0, 50.0, 0.0])
    nz = np.array([0, 0, 1.0])
    want = np.linalg.inv(S_f + S_o + np.outer(nz, nz)) - np.outer(nz, nz)
    np.testing.assert_allclose(relative_curvature_pinv(S_f, S_o, nz), want, atol=1e-15)
    # batched over leading axes
    stack = relative_curvature_pinv(np.broadcast_to(S_f, (4, 2, 3, 3)), np.zeros((3, 3)), np.broadcast_to(nz, (4, 2, 3)))
    assert stack.shape == (4, 2, 3, 3)


def test_rolling_rates_capsule_side_on_a_plane_is_finite_and_least_norm():
    """A capsule's cylindrical side on a flat object: zero relative curvature along the axis.

    Rolling about the axis moves the contact around the cylinder by r ω; rolling about the tangent
    direction across the axis has no unique solution and gets no rate (least norm), not infinity."""
    cap = Capsule(0.012, 0.01)
    c = np.array([0.012, 0.0, 0.004])  # on the straight side
    n = cap.normal(c)
    S_f = cap.shape_operator(c)
    assert abs(np.linalg.det(S_f + np.outer(n, n))) < 1e-12  # the former formula's matrix is singular
    w_axis = np.array([0, 0, 0.5])  # about the capsule axis (tangent to the surface here)
    cf, co = rolling_rates(S_f, np.zeros((3, 3)), n, np.zeros(3), w_axis)
    np.testing.assert_allclose(cf, [0, 0.012 * 0.5, 0], atol=1e-15)  # w × n / κ, around the cylinder
    np.testing.assert_allclose(co, cf)
    w_across = np.array([0, 0.5, 0])  # would move the contact along the axis: undetermined
    cf, _ = rolling_rates(S_f, np.zeros((3, 3)), n, np.zeros(3), w_across)
    np.testing.assert_allclose(cf, 0, atol=1e-15)
    # flat finger on a flat object: nothing determined, zero everywhere
    cf, _ = rolling_rates(np.zeros((3, 3)), np.zeros((3, 3)), n, np.zeros(3), w_axis + w_across)
    np.testing.assert_allclose(cf, 0)
