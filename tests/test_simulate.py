"""Grasp simulator: exact contacts, Montana's rolling, scenarios, sensors, objects, input errors."""

import numpy as np
import pytest

from kincontact.contact import rolling_rates
from kincontact.errors import InputError
from kincontact.hands.chain import dlr_hand_ii
from kincontact.sim.objects import BoxObject, ContactLeftFaceError, EllipsoidObject, SphereObject
from kincontact.sim.simulate import (
    PAPER_U,
    SegmentedSinusoidalMotion,
    SensorModel,
    SimulationError,
    box_scenario,
    paper_scenario,
    simulate_grasp,
    solve_grasp,
)
from kincontact.surfaces import direction_from_params

Q_GUESS = np.deg2rad([0.0, 66.0, 48.0, -18.0, 58.0, 59.0, 18.0, 58.0, 59.0])
CENTRE = np.array([0.0, 0.0, 0.05])


def _grasp(obj):
    hand = dlr_hand_ii()
    return hand, solve_grasp(hand, obj, direction_from_params(PAPER_U), Q_GUESS, (np.eye(3), CENTRE))


def _motion(centre, T=0.5):
    lin = np.array([[2.0, -3.0, 4.0]]) * 1e-3
    ang = np.array([[0.25, -0.1, 0.1]])
    return SegmentedSinusoidalMotion(lin, ang, T, centre)


@pytest.fixture(scope="module")
def sphere_run():
    hand, g = _grasp(SphereObject(0.035))
    mot = _motion(g.p_world_obj)
    res = simulate_grasp(hand, SphereObject(0.035), g.q, (g.R_world_obj, g.p_world_obj), mot, 0.5, 0.005,
                         contacts0=g.s, progress=False)
    return hand, res, mot


def _check_exact_contacts(hand, res):
    T = res.truth
    R, p, J = hand.kinematics(T["q"])
    obj = res.obj
    # contact point on the tip surface, in the world, and the same point on the object
    for i, surf in enumerate(hand.surfaces):
        assert np.max(np.abs(surf.phi(T["contact_point_tip"][:, i]))) < 1e-12
    cw = p + np.einsum("mfij,mfj->mfi", R, T["contact_point_tip"])
    assert np.max(np.abs(cw - T["contact_point_world"])) < 1e-12
    cow = T["object_pos"][:, None] + np.einsum("mij,mfj->mfi", T["object_rot"], T["contact_point_object"])
    assert np.max(np.linalg.norm(cow - cw, axis=-1)) < 1e-9
    # gap (independent: object's signed distance of the tip contact point) and opposite normals
    local = np.einsum("mji,mfj->mfi", T["object_rot"], cw - T["object_pos"][:, None])
    assert np.max(np.abs(obj.signed_distance(local))) < 1e-9
    assert np.max(np.abs(T["gap"])) < 1e-9
    n_obj = np.einsum("mij,mfj->mfi", T["object_rot"], obj.normal(T["contact_point_object"]))
    assert np.max(np.linalg.norm(T["normal_world"] + n_obj, axis=-1)) < 1e-9
    n_tip = np.stack([s.normal(T["contact_point_tip"][:, i]) for i, s in enumerate(hand.surfaces)], axis=1)
    assert np.allclose(np.einsum("mfij,mfj->mfi", R, n_tip), T["normal_world"], atol=1e-12)
    # rolling with twist: material velocities of finger and object agree at the contact
    V = np.einsum("mfij,mj->mfi", J, T["qd"])
    d = cw - p
    v_tip = V[..., :3] + np.cross(V[..., 3:], d)
    v_obj = T["object_lin_vel"][:, None] + np.cross(T["object_ang_vel"][:, None], cw)
    assert np.max(np.linalg.norm(v_tip - v_obj, axis=-1)) < 1e-9


def test_sphere_contacts_stay_exact(sphere_run):
    hand, res, _ = sphere_run
    _check_exact_contacts(hand, res)
    assert res.info["max_gap"] < 1e-12 and res.info["max_slip"] < 1e-12
    # the contacts really roll
    du = np.abs(res.truth["u"][:, :, 1] - res.truth["u"][0, :, 1]).max()
    assert du > np.deg2rad(3)


def test_contact_motion_follows_rolling_rates(sphere_run):
    """Finite differences of the true contact locations agree with Montana's equations (true curvatures)."""
    hand, res, _ = sphere_run
    T = res.truth
    t = res.t
    R, p, J = hand.kinematics(T["q"])
    V = np.einsum("mfij,mj->mfi", J, T["qd"])
    cw = T["contact_point_world"]
    v_rel = T["object_lin_vel"][:, None] + np.cross(T["object_ang_vel"][:, None], cw) - (V[..., :3] + np.cross(V[..., 3:], cw - p))
    w_rel = T["object_ang_vel"][:, None] - V[..., 3:]
    S_f = np.stack([s.shape_operator(T["contact_point_tip"][:, i]) for i, s in enumerate(hand.surfaces)], axis=1)
    S_f = np.einsum("mfij,mfjk,mflk->mfil", R, S_f, R)
    Ro = T["object_rot"]
    S_o = np.einsum("mij,mfjk,mlk->mfil", Ro, res.obj.shape_operator(T["contact_point_object"]), Ro)
    cf, co = rolling_rates(S_f, S_o, T["normal_world"], v_rel, w_rel)
    cf_tip = np.einsum("mfji,mfj->mfi", R, cf)
    co_obj = np.einsum("mji,mfj->mfi", Ro, co)
    dt = t[2] - t[0]
    fd_tip = (T["contact_point_tip"][2:] - T["contact_point_tip"][:-2]) / dt
    fd_obj = (T["contact_point_object"][2:] - T["contact_point_object"][:-2]) / dt
    scale = np.max(np.linalg.norm(cf_tip, axis=-1))
    assert scale > 1e-3  # the contact moves over the tips by mm/s
    assert np.max(np.abs(fd_tip - cf_tip[1:-1])) < 2e-3 * scale
    assert np.max(np.abs(fd_obj - co_obj[1:-1])) < 2e-3 * np.max(np.linalg.norm(co_obj, axis=-1))


def test_object_twist_is_world(sphere_run):
    _, res, mot = sphere_run
    T = res.truth
    dt = res.t[1] - res.t[0]
    fd = (T["object_pos"][2:] - T["object_pos"][:-2]) / (2 * dt)
    v_centre = T["object_lin_vel"] + np.cross(T["object_ang_vel"], T["object_pos"])
    assert np.max(np.abs(fd - v_centre[1:-1])) < 2e-3 * np.max(np.abs(v_centre))  # O(dt^2) differences
    centre = np.array([mot.center(t) for t in res.t])  # closed form
    assert np.max(np.abs(T["object_pos"] - centre)) < 1e-12
    assert np.allclose(T["object_pos"][0], T["object_pos"][-1], atol=1e-9)  # one full period
    assert np.allclose(np.einsum("mji,mjk->mik", T["object_rot"], T["object_rot"]), np.eye(3), atol=1e-12)


def test_ellipsoid_object_uses_true_curvature():
    obj = EllipsoidObject([0.04, 0.035, 0.03])
    hand, g = _grasp(obj)
    res = simulate_grasp(hand, obj, g.q, (g.R_world_obj, g.p_world_obj), _motion(g.p_world_obj, 0.25), 0.25, 0.01,
                         substeps=2, contacts0=g.s, progress=False)
    _check_exact_contacts(hand, res)
    # the RK4 prediction (which uses rolling_rates with both curvatures) needed (almost) no correction
    assert res.info["max_correction"] < 1e-10


def test_paper_scenario_initial_contacts():
    res = paper_scenario(t_end=0.1, progress=False)
    assert np.max(np.abs(res.truth["u"][0] - PAPER_U)) < 1e-9
    assert np.max(np.abs(res.truth["gap"])) < 1e-9
    assert res.joint_log.joint_names == res.hand.joint_names
    assert res.fingertip_log.finger_names == ("thumb_tip", "index_tip", "middle_tip")
    assert res.fingertip_log.tip_pos.shape == (5, 3, 3) and res.joint_log.q.shape == (5, 9)
    assert res.truth["object_pos"][0][2] == pytest.approx(0.05, abs=2e-3)
    sc = res.scene()
    assert sc.n == 3 and sc.contact_types[0].value == "rolling_twist"


def test_box_scenario_flat_faces():
    res = box_scenario(t_end=0.5, progress=False)
    hand = res.hand
    _check_exact_contacts(hand, res)
    assert sorted(res.initial.patch.tolist()) == [1, 3, 4]  # three different faces
    assert np.all(res.obj.shape_operator(res.truth["contact_point_object"]) == 0)


def test_box_contact_leaving_face_raises():
    box = BoxObject([0.02, 0.03, 0.01])
    assert box.patch_of(np.array([0.0, 0.0, 0.01])) == 4
    assert np.allclose(box.point_with_normal(np.array([0.1, 0.0, 1.0]), near=[0.005, 0.007, 0.0]), [0.005, 0.007, 0.01])
    box.check_patch(np.array([0.019, 0.0, 0.01]), 4)
    with pytest.raises(ContactLeftFaceError, match=r"left face \+z"):
        box.check_patch(np.array([0.021, 0.0, 0.01]), 4)


def test_objects_point_with_normal():
    rng = np.random.default_rng(0)
    n = rng.standard_normal((10, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for obj in (SphereObject(0.03), EllipsoidObject([0.04, 0.02, 0.03])):
        p = obj.point_with_normal(n)
        assert np.max(np.abs(obj.signed_distance(p))) < 1e-15
        assert np.allclose(obj.normal(p), n, atol=1e-12)
    S = SphereObject(0.03).shape_operator(0.03 * n)
    assert np.allclose(S, (np.eye(3) - n[:, :, None] * n[:, None, :]) / 0.03)


def test_sensor_noise_statistics():
    rng = np.random.default_rng(1)
    t = np.arange(4000) * 0.01
    q = np.sin(t)[:, None] * np.ones((1, 3))
    qd = np.cos(t)[:, None] * np.ones((1, 3))
    sm = SensorModel(q_noise_std=1e-3, qd_noise_std=2e-2)
    qm, qdm = sm.measure(t, q, qd, rng)
    assert np.std(qm - q) == pytest.approx(1e-3, rel=0.05)
    assert np.std(qdm - qd) == pytest.approx(2e-2, rel=0.05)
    sq = SensorModel(q_quantization=1e-3)
    qm, _ = sq.measure(t, q, qd, rng)
    assert np.allclose(qm / 1e-3, np.round(qm / 1e-3))
    assert np.std(qm - q) == pytest.approx(1e-3 / np.sqrt(12), rel=0.1)
    fd = SensorModel(q_noise_std=1e-4, velocity="finite_difference")
    _, qdm = fd.measure(t, q, qd, rng)
    err = (qdm - qd)[1:-1]
    assert np.var(err) == pytest.approx(fd.velocity_variance(0.01), rel=0.1)


def test_simulated_log_has_sensor_noise():
    res = paper_scenario(noise=1e-3, seed=3, t_end=1.0, progress=False)
    e = res.joint_log.q - res.truth["q"]
    assert np.std(e) == pytest.approx(1e-3, rel=0.15)
    assert res.fingertip_log.twist_cov is not None
    res2 = paper_scenario(noise=1e-3, seed=3, t_end=1.0, progress=False)
    assert np.array_equal(res2.joint_log.q, res.joint_log.q)


def test_unsupported_contacts_and_singularity():
    hand, g = _grasp(SphereObject(0.035))
    args = (hand, SphereObject(0.035), g.q, (g.R_world_obj, g.p_world_obj), _motion(g.p_world_obj), 0.1, 0.01)
    with pytest.raises(SimulationError, match="'sliding' cannot be kept"):
        simulate_grasp(*args, contact="sliding", progress=False)
    with pytest.raises(SimulationError, match="near a singular configuration"):
        simulate_grasp(*args, singular_tol=0.9, progress=False)


def test_bad_input():
    hand, g = _grasp(SphereObject(0.035))
    obj = SphereObject(0.035)
    pose = (g.R_world_obj, g.p_world_obj)
    mot = _motion(g.p_world_obj)
    with pytest.raises(InputError, match="q0"):
        simulate_grasp(hand, obj, g.q[:5], pose, mot, 0.1, 0.01)
    with pytest.raises(InputError, match="does not touch the object"):
        simulate_grasp(hand, obj, g.q + 0.05, pose, mot, 0.1, 0.01)
    with pytest.raises(InputError, match="object_twist_fn"):
        simulate_grasp(hand, obj, g.q, pose, "nope", 0.1, 0.01)
    with pytest.raises(InputError, match="object_twist_fn"):
        simulate_grasp(hand, obj, g.q, pose, lambda t: np.zeros(5), 0.1, 0.01, progress=False)
    with pytest.raises(InputError, match="t_end"):
        simulate_grasp(hand, obj, g.q, pose, mot, 0.001, 0.01)
    with pytest.raises(InputError, match="dt_sample"):
        simulate_grasp(hand, obj, g.q, pose, mot, 0.1, -1.0)
    with pytest.raises(InputError, match="substeps"):
        simulate_grasp(hand, obj, g.q, pose, mot, 0.1, 0.01, substeps=0)
    with pytest.raises(InputError, match="unknown contact type"):
        simulate_grasp(hand, obj, g.q, pose, mot, 0.1, 0.01, contact="glue")
    with pytest.raises(InputError, match="not a rotation"):
        simulate_grasp(hand, obj, g.q, (np.ones((3, 3)), g.p_world_obj), mot, 0.1, 0.01)
    with pytest.raises(InputError, match="kincontact.sim.objects"):
        simulate_grasp(hand, "ball", g.q, pose, mot, 0.1, 0.01)
    with pytest.raises(InputError, match="velocity"):
        SensorModel(velocity="psychic")
    with pytest.raises(InputError, match="q_noise_std"):
        SensorModel(q_noise_std=-1)
    with pytest.raises(InputError, match="noise"):
        paper_scenario(noise=-1.0, t_end=0.05, progress=False)
    with pytest.raises(InputError, match="positive"):
        SphereObject(-0.01)


def test_drift_correction_restores_contact():
    from kincontact.sim.simulate import _Geometry, _project_contacts

    obj = EllipsoidObject([0.04, 0.035, 0.03])
    hand, g = _grasp(obj)
    rng = np.random.default_rng(2)
    q = g.q + 1e-4 * rng.standard_normal(hand.nq)
    s = g.s + 1e-3 * rng.standard_normal(g.s.shape)
    co = g.contact_point_object + 1e-4 * rng.standard_normal((3, 3))
    q2, Ro, po, s2, co2, err = _project_contacts(hand, obj, q, g.R_world_obj, g.p_world_obj, s, co, g.patch, free_q=True)
    geo = _Geometry(hand, obj, q2, Ro, po, s2, co2, g.patch)
    assert err < 1e-12 and np.max(np.abs(geo.gap(obj))) < 1e-12
    assert np.max(np.linalg.norm(geo.nf + geo.now, axis=1)) < 1e-12
    assert np.allclose(po, g.p_world_obj) and np.allclose(Ro, g.R_world_obj)  # the prescribed object is not moved
    assert np.max(np.abs(q2 - q)) < 1e-3
