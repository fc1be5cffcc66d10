"""The convex-object test of reported contacts and the marking of undetermined ones."""

import numpy as np
import pytest

from kincontact.convexity import behind, impossible, mark_undetermined, reach
from kincontact.result import ObserverResult
from kincontact.scene import Scene
from kincontact.surfaces import Sphere

R_OBJ, R_TIP = 0.035, 0.012


def _grasp(k: int = 4, seed: int = 0):
    """Sphere tips (tip frames without rotation) touching a 35 mm sphere at the origin from ``k`` directions:
    world points, outward tip normals, tip positions."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[0] = -u[1:].sum(0) / np.linalg.norm(u[1:].sum(0))  # the first squeezes against the others
    p = R_OBJ * u
    centres = (R_OBJ + R_TIP) * u
    return p, -u, centres


def _one_sample(p, n, cov):
    k = len(p)
    shape = np.broadcast_to(np.eye(3) / R_TIP, (1, k, 3, 3)).copy()  # a sphere tip: S = I / r (tangent part used)
    for i in range(k):
        P = np.eye(3) - np.outer(n[i], n[i])
        shape[0, i] = P / R_TIP
    return p[None], n[None], shape, np.broadcast_to(cov, (1, k, 3, 3)).copy(), np.ones((1, k), dtype=bool)


def test_true_contacts_on_a_convex_object_are_possible_and_the_far_side_of_a_tip_is_not():
    p, n, c = _grasp()
    cov = np.eye(3) * (0.5e-3) ** 2
    score, depth = behind(*_one_sample(p, n, cov))
    assert np.all(depth >= 0) and np.all(score > 0)
    # finger 0's contact on the back of its tip: the others lie behind its (flipped) tangent plane
    p2, n2 = p.copy(), n.copy()
    p2[0] = c[0] - R_TIP * n[0]
    n2[0] = -n[0]
    bad = impossible(*_one_sample(p2, n2, cov), z=2.0)
    assert bad[0, 0]
    assert bad[0].sum() == 1, "only the finger whose contact is impossible"
    # a covariance that spans the tip makes it possible again (nothing is claimed)
    assert not impossible(*_one_sample(p2, n2, np.eye(3) * 0.05**2), z=2.0)[0, 0]
    # a finger out of contact neither tests nor is tested
    args = list(_one_sample(p2, n2, cov))
    args[4][0, 0] = False
    assert not impossible(*args, z=2.0).any()


def test_the_depths_variance_is_its_first_order_propagation():
    """var d_01 from the covariances against finite differences of d_01 = n_0 · (p_1 − p_0) with the point p_0
    moved on its tip (its normal moving with it) and p_1 moved freely."""
    u = np.array([[0.0, 0.0, 1.0], [np.sin(1.0), 0.0, np.cos(1.0)]])  # two contacts 57° apart on the object
    p, n, c = R_OBJ * u, -u, (R_OBJ + R_TIP) * u
    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 3)) * 1e-3
    T0 = np.eye(3) - np.outer(n[0], n[0])
    covs = np.stack([T0 @ A @ A.T @ T0, A @ A.T])  # a tip point's covariance is tangent; the other's full
    tip = Sphere(R_TIP)
    args = _one_sample(p, n, np.eye(3))

    def d(dp0, dp1):
        q0 = c[0] + tip.point(tip.direction_of(p[0] - c[0] + dp0))
        n0 = (q0 - c[0]) / R_TIP  # outward tip normal at the moved point
        return float(n0 @ (p[1] + dp1 - q0))

    h = 1e-7
    g0 = np.array([(d(h * e, 0) - d(-h * e, 0)) / (2 * h) for e in np.eye(3)])
    g1 = np.array([(d(0, h * e) - d(0, -h * e)) / (2 * h) for e in np.eye(3)])
    var_fd = g0 @ covs[0] @ g0 + g1 @ covs[1] @ g1
    score, depth = behind(*args[:3], covs[None], args[4])
    assert depth[0, 0] == pytest.approx(d(0, 0), rel=1e-12)
    assert score[0, 0] == pytest.approx(d(0, 0) / np.sqrt(var_fd), rel=1e-5)


def _result(p, n, c, cov):
    k = len(p)
    c_tip = p - c  # tip frames at the tip centres, unrotated
    return ObserverResult(
        finger_names=tuple(f"f{i}" for i in range(k)), t=np.zeros(1), s=(c_tip / R_TIP)[None], u=np.zeros((1, k, 2)),
        contact_point_tip=c_tip[None], contact_point_world=p[None], normal_world=n[None], point_cov_tip=cov[None].copy(),
        object_lin_vel=np.zeros((1, 3)), object_ang_vel=np.zeros((1, 3)), consistent=np.ones((1, k), bool),
        in_contact=np.ones((1, k), bool), inconsistency=np.zeros((1, k)), iterations=np.zeros(1, int), curvature=np.zeros((1, k)),
        chi2=np.zeros(1), cycle_time=np.zeros(1))


def _tangent_cov(n, sd):
    return np.stack([sd**2 * (np.eye(3) - np.outer(v, v)) for v in n])


def test_an_impossible_contact_is_reported_undetermined_with_a_tangent_spread_of_the_tips_size():
    p, n, c = _grasp()
    k = len(p)
    p[0] = c[0] - R_TIP * n[0]  # finger 0 reported on the back of its tip
    n[0] = -n[0]
    cov = _tangent_cov(n, 0.5e-3)
    res = _result(p, n, c, cov)
    scene = Scene(tuple(res.finger_names), (Sphere(R_TIP),) * k, "rolling_twist")
    bad, und = mark_undetermined(res, scene, np.broadcast_to(np.eye(3), (1, k, 3, 3)), z=2.0, max_point_std=0.25)
    assert bad[0].tolist() == [True] + [False] * (k - 1) and und[0].tolist() == bad[0].tolist()
    assert res.init["impossible"] is bad and res.init["undetermined"] is und
    C0 = res.point_cov_tip[0, 0]
    np.testing.assert_allclose(C0, cov[0] + R_TIP**2 * (np.eye(3) - np.outer(n[0], n[0])), rtol=1e-12, atol=1e-20)
    assert abs(n[0] @ C0 @ n[0]) < 1e-12 * np.trace(C0), "the covariance stays in the tangent plane"
    np.testing.assert_array_equal(res.point_cov_tip[0, 1:], cov[1:])
    # without the convexity test nothing is marked: the covariance is narrow
    res2 = _result(p, n, c, cov)
    bad2, und2 = mark_undetermined(res2, scene, np.broadcast_to(np.eye(3), (1, k, 3, 3)), z=None, max_point_std=0.25)
    assert not bad2.any() and not und2.any()
    np.testing.assert_array_equal(res2.point_cov_tip[0], cov)


def test_a_contact_wider_than_a_quarter_of_the_tip_is_undetermined_along_its_wide_direction():
    p, n, c = _grasp()
    k = len(p)
    cov = _tangent_cov(n, 0.5e-3)
    t0 = np.cross(n[0], [1.0, 0, 0])
    t0 /= np.linalg.norm(t0)
    cov[0] += (4e-3) ** 2 * np.outer(t0, t0)  # 4 mm along one tangent direction: wider than 3 mm
    res = _result(p, n, c, cov)
    scene = Scene(tuple(res.finger_names), (Sphere(R_TIP),) * k, "rolling_twist")
    bad, und = mark_undetermined(res, scene, np.broadcast_to(np.eye(3), (1, k, 3, 3)), z=2.0, max_point_std=0.25)
    assert not bad.any() and und[0].tolist() == [True] + [False] * (k - 1)
    added = res.point_cov_tip[0, 0] - cov[0]
    w, V = np.linalg.eigh(added)
    np.testing.assert_allclose(w, [0, 0, R_TIP**2], atol=1e-12)
    assert abs(abs(V[:, -1] @ t0) - 1) < 1e-9, "the tip's size added along the wide direction only"


def test_the_far_side_is_impossible_even_when_the_other_contacts_are_uncertain():
    """With the others' contacts uncertain over their whole tips the point test has no power; the bound over
    each other tip (its origin plus its reach) still puts them behind a far-side tangent plane."""
    p, n, c = _grasp()
    k = len(p)
    p[0] = c[0] - R_TIP * n[0]  # finger 0 on the back of its tip
    n[0] = -n[0]
    cov = _tangent_cov(n, 0.5e-3)
    cov[1:] = np.eye(3) * 0.1**2  # the others with a 100 mm standard deviation
    args = _one_sample(p, n, cov)
    assert not impossible(*args, z=2.0).any()
    reach_ = np.array([reach(Sphere(R_TIP))] * k)
    assert reach_[0] == pytest.approx(R_TIP, rel=0.011)
    bad = impossible(*args, z=2.0, centres=c[None], reaches=reach_)
    assert bad[0].tolist() == [True] + [False] * (k - 1)
    # the true contacts pass the bound too
    p2, n2, _ = _grasp()
    assert not impossible(*_one_sample(p2, n2, cov), z=2.0, centres=c[None], reaches=reach_).any()
