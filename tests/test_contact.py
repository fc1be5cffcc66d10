"""Contact kinematics: adjoint, free bases, Montana's rolling rates."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincontact.contact import ContactType, adjoint, contact_jacobian, free_basis, rolling_rates, skew
from kincontact.errors import InputError
from kincontact.surfaces import Sphere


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
