"""Batch identification: derivatives, recovery of ground truth, identifiability, invariances, bad input."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kincontact import _baseline
from kincontact.errors import InputError
from kincontact.identify import IdentifyOptions, Outcome, identify
from kincontact.logs import FingertipLog
from kincontact.measure import Problem, evaluate, pinv_sym, retract
from kincontact.scene import Scene
from kincontact.solvability import expected_constraints, paper_case, solvability
from kincontact.solver import Status
from kincontact.surfaces import Capsule, Ellipsoid, Sphere
from kincontact.synthetic import synthetic_log

TIPS = [Sphere(0.012), Ellipsoid([0.008, 0.010, 0.014]), Capsule(0.012, 0.010), Sphere(0.010), Ellipsoid([0.010, 0.012, 0.009])]
TYPES = ["rolling_twist", "rolling", "sliding"]


def scene(n, ct="rolling_twist", tips=TIPS):
    return Scene.uniform(tips[:n], ct)


def err(res, truth):
    return np.linalg.norm(res.contact_point_tip - truth["contact_point_tip"], axis=-1)


@pytest.mark.parametrize("ct", TYPES + [("rolling", "rolling_twist", "sliding")])
def test_gradient_and_jacobian_against_finite_differences(ct):
    sc = Scene(("a", "b", "c"), TIPS[:3], ct)
    log, tr = synthetic_log(sc, m=15, rng=4, noise=0.01)
    pb = Problem.from_log(log, sc)
    s = retract(tr["s"][None], np.random.default_rng(1).normal(scale=0.15, size=(1, 3, 2)))
    ev = evaluate(pb, s, full_jacobian=True)
    h = 1e-6
    g = np.zeros(6)
    for k in range(6):
        dl = np.zeros((1, 3, 2))
        dl.reshape(-1)[k] = h
        g[k] = (evaluate(pb, retract(s, dl), jacobian=False).cost[0] - evaluate(pb, retract(s, -dl), jacobian=False).cost[0]) / (2 * h)
    if ct == "sliding":  # three sliding fingers determine nothing: the cost is flat
        c = ev.cost[0]
        assert np.abs(g).max() < 1e-6 * c and np.abs(ev.Jte).max() < 1e-9 * c
        return
    np.testing.assert_allclose(2 * ev.Jte[0], g, rtol=1e-6, atol=1e-9 * np.abs(g).max())
    # at an exact solution Kaufman's Jacobian is the exact Jacobian of the projected residual
    log0, tr0 = synthetic_log(sc, m=6, rng=5)
    pb0 = Problem.from_log(log0, sc)
    s0 = tr0["s"][None]
    J = evaluate(pb0, s0, full_jacobian=True).J[0]
    for k in range(6):
        dl = np.zeros((1, 3, 2))
        dl.reshape(-1)[k] = h
        fd = (
            evaluate(pb0, retract(s0, dl), jacobian=False).residual[0] - evaluate(pb0, retract(s0, -dl), jacobian=False).residual[0]
        ) / (2 * h)
        np.testing.assert_allclose(J[..., k], fd, atol=1e-6 * np.abs(J).max(), err_msg=f"column {k}")


def test_finger_weights_are_a_covariance_inflation():
    """``Problem.weighted(weight=w)`` is the problem whose twist covariance is divided by ``w`` (the robust
    weights of the window estimator rely on it): same residuals, object twist and gradient."""
    sc = scene(4)
    log, tr = synthetic_log(sc, m=12, rng=8, noise=0.01)
    w = np.random.default_rng(2).uniform(0.05, 1.0, size=(log.m, sc.n))
    a = Problem.from_log(log, sc).weighted(weight=w)
    b = Problem.from_arrays(log.tip_rot, log.tip_pos, log.twists, sc, log.twist_cov / w[..., None, None])
    s = retract(tr["s"][None], np.random.default_rng(3).normal(scale=0.1, size=(1, 4, 2)))
    ea, eb = evaluate(a, s), evaluate(b, s)
    np.testing.assert_allclose(ea.cost, eb.cost, rtol=1e-10)
    np.testing.assert_allclose(ea.V, eb.V, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ea.Jte, eb.Jte, rtol=1e-9, atol=1e-12 * np.abs(eb.Jte).max())
    # and it is not the unweighted problem
    assert abs(evaluate(Problem.from_log(log, sc), s).cost[0] - ea.cost[0]) > 0.1 * ea.cost[0]


@pytest.mark.parametrize("ct", ["rolling_twist", "rolling"])
@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_cold_start_recovers_exact_contacts(ct, n):
    for seed in range(2):
        sc = scene(n, ct)
        log, tr = synthetic_log(sc, m=30, rng=100 * n + seed)
        res = identify(log, sc)
        assert err(res, tr).max() < 1e-6, (res.summary(), err(res, tr))
        assert res.identifiable.all()
        assert res.outcome is not Outcome.NOT_IDENTIFIABLE
        np.testing.assert_allclose(res.normal_world, tr["normal_world"], atol=1e-6)
        # object twist (WORLD) and contact velocities follow (eq. 10)
        vo, wo = tr["object_twist"][:, :3], tr["object_twist"][:, 3:]
        c = tr["contact_point_world"]
        v_true = vo[:, None] + np.cross(wo[:, None], c)
        v_est = res.object_lin_vel[:, None] + np.cross(res.object_ang_vel[:, None], c)
        np.testing.assert_allclose(v_est, v_true, atol=1e-6 * sc.L)
        if not (n == 2 and ct == "rolling_twist"):  # two contacts with twist: rotation about their line is unseen
            np.testing.assert_allclose(res.object_ang_vel, wo, atol=1e-6)
        constrained = [0, 1, 2] if ct == "rolling_twist" else [0, 1, 2, 5]
        assert np.abs(res.contact_velocity[..., constrained]).max() < 1e-6


@pytest.mark.parametrize("tip", [Sphere(0.012), Ellipsoid([0.008, 0.010, 0.014]), Capsule(0.012, 0.010)], ids=repr)
@pytest.mark.parametrize("colat_deg", [0.0, 0.5, 2.0])
def test_contacts_at_and_near_the_apex(tip, colat_deg):
    sc = Scene.uniform([tip] * 3, "rolling_twist")
    u = np.array([[0.3, np.deg2rad(colat_deg)], [2.0, np.deg2rad(colat_deg)], [-1.0, np.deg2rad(1.0)]])
    log, tr = synthetic_log(sc, u, m=30, rng=7)
    res = identify(log, sc)
    assert err(res, tr).max() < 1e-6
    # and from a start 20 degrees away on the other side of the pole
    res2 = identify(log, sc, u0=u + np.array([np.pi, np.deg2rad(20)]))
    assert err(res2, tr).max() < 1e-6


def test_sliding_identifies_nothing_below_four_fingers_and_normals_up_to_sign_above():
    for n in (2, 3):
        sc = scene(n, "sliding")
        log, _ = synthetic_log(sc, m=30, rng=n)
        res = identify(log, sc)
        assert not res.identifiable.any()
        assert res.outcome is Outcome.NOT_IDENTIFIABLE
        assert res.report.total_rank == 0
        assert np.all(np.isinf(res.point_cov_tip))
    sc = scene(4, "sliding", [Sphere(0.012)] * 4)
    log, tr = synthetic_log(sc, m=40, rng=9)
    res = identify(log, sc)
    assert res.report.total_rank == 8  # normals determined ...
    dots = np.abs(np.sum(res.normal_world * tr["normal_world"], axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-6)  # ... up to sign
    assert any(a.differs.any() for a in res.report.alternatives)  # the sign flips are reported
    assert not res.identifiable.all()


def test_rigid_motion_determines_nothing():
    sc = scene(3)
    log, _ = synthetic_log(sc, m=30, rng=3, rigid=True)
    res = identify(log, sc)
    assert res.outcome is Outcome.NOT_IDENTIFIABLE and not res.identifiable.any()
    assert res.report.total_rank == 0


def test_two_fingers_with_twist_mirror_ambiguity_from_one_configuration():
    sc = scene(2)
    log, tr = synthetic_log(sc, m=40, rng=3, pose_spread=0.0)
    res = identify(log, sc)
    assert res.report.constraints_per_sample == 1
    assert not res.identifiable.all()
    assert len(res.report.alternatives) >= 3  # each contact mirrored along the line through both
    # every reported solution fits: the truth is among them
    cands = [res.contact_point_tip] + [a.contact_point_tip for a in res.report.alternatives]
    assert min(np.linalg.norm(c - tr["contact_point_tip"], axis=-1).max() for c in cands) < 1e-6
    # with varied configurations the mirror no longer fits: identified
    log, tr = synthetic_log(sc, m=40, rng=3, pose_spread=0.1)
    res = identify(log, sc)
    assert res.identifiable.all() and err(res, tr).max() < 1e-6


def test_constraint_counts_and_paper_table():
    assert paper_case(3, 3) == 2 and paper_case(2, 3) == 3 and paper_case(6, 3) == 1 and paper_case(3, 4) == 1
    for ct in TYPES:
        for n in (2, 3, 4, 5):
            sol = solvability(scene(n, ct))
            assert sol.per_sample == min(expected_constraints(n, ct), 2 * n), (ct, n)
    # the paper's counting calls n = 2 with twist underdetermined; the rank says otherwise
    sol = solvability(scene(2))
    assert sol.paper_case == 3 and sol.determined == 4


def test_noise_errors_agree_with_reported_covariance():
    sc = scene(3, "rolling_twist", [Sphere(0.012)] * 3)
    d2 = []
    for k in range(40):
        log, tr = synthetic_log(sc, m=60, rng=1000 + k, noise=0.02)
        res = identify(log, sc, u0=tr["u"])
        for i in range(3):
            e = res.contact_point_tip[i] - tr["contact_point_tip"][i]
            d2.append(e @ np.linalg.pinv(res.point_cov_tip[i], rcond=1e-8) @ e)
    d2 = np.array(d2)
    # chi-square with 2 degrees of freedom: mean 2, 95 % below 5.99
    assert 1.6 < d2.mean() < 2.5
    assert 0.9 < np.mean(d2 < 5.99) < 0.99


def test_agrees_with_least_squares_over_all_unknowns():
    sc = scene(3, "rolling_twist", [Sphere(0.012)] * 3)
    log, tr = synthetic_log(sc, m=12, rng=2, noise=0.01)
    pb = Problem.from_log(log, sc)
    res = identify(log, sc, u0=tr["u"])
    u_ls, out = _baseline.solve(pb, tr["u"])
    # same minimum; least_squares (finite-difference Jacobian) stops slightly above it
    np.testing.assert_allclose(u_ls, res.u, atol=1e-5)
    assert res.cost <= 2 * out.cost * (1 + 1e-12)
    np.testing.assert_allclose(2 * out.cost, res.cost, rtol=1e-8)


def _transform_log(log, Rw, tw, scale=1.0):
    return FingertipLog(
        log.t,
        scale * (np.einsum("ij,mfj->mfi", Rw, log.tip_pos) + tw),
        np.einsum("ij,mfjk->mfik", Rw, log.tip_rot),
        scale * np.einsum("ij,mfj->mfi", Rw, log.tip_lin_vel),
        np.einsum("ij,mfj->mfi", Rw, log.tip_ang_vel),
        log.finger_names,
    )


@pytest.fixture(scope="module")
def noisy_case():
    sc = Scene(("a", "b", "c", "d"), TIPS[:4], ("rolling_twist", "rolling", "rolling_twist", "rolling"))
    log, tr = synthetic_log(sc, m=40, rng=11, noise=0.01)
    log = FingertipLog(log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names)
    opts = IdentifyOptions(step_tol=1e-14, cost_tol=0.0, grad_tol=0.0)
    return sc, log, tr, opts, identify(log, sc, options=opts)


def test_invariance_to_world_frame(noisy_case):
    sc, log, tr, opts, base = noisy_case
    Rw = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    tw = np.array([0.4, -0.7, 1.3])
    res = identify(_transform_log(log, Rw, tw), sc, options=opts)
    np.testing.assert_allclose(res.contact_point_tip, base.contact_point_tip, rtol=1e-9, atol=1e-9 * sc.L)
    np.testing.assert_allclose(res.contact_point_world, np.einsum("ij,mfj->mfi", Rw, base.contact_point_world) + tw, atol=1e-9 * sc.L)
    np.testing.assert_allclose(res.cost, base.cost, rtol=1e-9)
    # object twist: the velocity of the object point at a contact, rotated
    c = base.contact_point_world[:, 0]
    v_c = base.object_lin_vel + np.cross(base.object_ang_vel, c)
    c2 = res.contact_point_world[:, 0]
    v_c2 = res.object_lin_vel + np.cross(res.object_ang_vel, c2)
    np.testing.assert_allclose(v_c2, v_c @ Rw.T, atol=1e-9 * np.abs(v_c).max())


def test_invariance_to_finger_order(noisy_case):
    sc, log, tr, opts, base = noisy_case
    perm = [2, 0, 3, 1]
    res = identify(log.select(perm), sc.select(perm), options=opts)
    np.testing.assert_allclose(res.contact_point_tip, base.contact_point_tip[perm], rtol=1e-9, atol=1e-9 * sc.L)
    np.testing.assert_allclose(res.cost, base.cost, rtol=1e-9)


def test_invariance_to_unit_of_length(noisy_case):
    sc, log, tr, opts, base = noisy_case
    k = 1000.0  # millimetres
    res = identify(_transform_log(log, np.eye(3), np.zeros(3), k), sc.scaled(k), options=opts)
    np.testing.assert_allclose(res.contact_point_tip, k * base.contact_point_tip, rtol=1e-9, atol=1e-9 * k * sc.L)
    np.testing.assert_allclose(res.u, base.u, atol=1e-9)
    np.testing.assert_allclose(res.cost, base.cost, rtol=1e-9)
    np.testing.assert_allclose(res.point_cov_tip, k**2 * base.point_cov_tip, rtol=1e-6)


def test_start_at_optimum_and_bad_input():
    sc = scene(3)
    log, tr = synthetic_log(sc, m=10, rng=1)
    res = identify(log, sc, u0=tr["u"])
    assert res.status is Status.ZERO_COST and res.outcome is Outcome.IDENTIFIED and res.iterations == 0
    with pytest.raises(InputError, match="u0"):
        identify(log, sc, u0=np.zeros((2, 2)))
    with pytest.raises(InputError, match="finger count mismatch"):
        identify(log, scene(2))
    with pytest.raises(InputError, match="not a rotation"):
        FingertipLog(log.t, log.tip_pos, log.tip_rot * 1.01, log.tip_lin_vel, log.tip_ang_vel)
    bad = log.tip_lin_vel.copy()
    bad[3, 1, 2] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        FingertipLog(log.t, log.tip_pos, log.tip_rot, bad, log.tip_ang_vel)
    with pytest.raises(InputError, match="no samples"):
        FingertipLog(log.t[:0], log.tip_pos[:0], log.tip_rot[:0], log.tip_lin_vel[:0], log.tip_ang_vel[:0])


def _strip_cov(log):
    return FingertipLog(log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names)


@pytest.mark.parametrize("case", ["radius_in_metres", "transposed_rotations", "non_rigid"])
def test_model_that_does_not_fit_is_reported(case):
    """Wrong units, transposed rotations and a non-rigid object: the cost is far above what the noise
    explains, so the result says so instead of claiming contacts (the same data, right, pass)."""
    sc = scene(3, "rolling_twist", [Sphere(0.012)] * 3)
    log, _ = synthetic_log(sc, m=50, rng=21, noise=1e-3)
    ok = identify(log, sc)
    assert ok.outcome is not Outcome.MODEL_MISFIT and ok.identifiable.all() and 0.5 < ok.report.fit_ratio < 2
    bad_sc = sc
    if case == "radius_in_metres":
        bad_sc = scene(3, "rolling_twist", [Sphere(12.0)] * 3)
    elif case == "transposed_rotations":
        log = FingertipLog(
            log.t, log.tip_pos, np.swapaxes(log.tip_rot, -1, -2), log.tip_lin_vel, log.tip_ang_vel, log.finger_names, log.twist_cov
        )
    else:  # every tip's velocity disturbed independently, 20 times the noise: no rigid object explains it
        g = np.random.default_rng(0)
        lv = log.tip_lin_vel + g.normal(scale=0.02 * sc.L, size=log.tip_lin_vel.shape)
        log = FingertipLog(log.t, log.tip_pos, log.tip_rot, lv, log.tip_ang_vel, log.finger_names, log.twist_cov)
    res = identify(log, bad_sc)
    assert res.outcome is Outcome.MODEL_MISFIT and not res.identifiable.any()
    assert res.report.fit_ratio > 100 and np.all(np.isinf(res.point_cov_tip))
    assert "does not fit" in res.summary()


def test_misfit_without_a_noise_level_from_a_time_series():
    """No covariance given: the noise comes from the twists' high-frequency content. A smooth time series
    of fixed contacts with white noise fits; the same with a smooth non-rigid part does not."""
    sc = scene(3, "rolling_twist", [Sphere(0.012)] * 3)
    log, _ = synthetic_log(sc, m=80, rng=5, pose_spread=0.0)
    # a smooth series: each sample's twists scaled by a slow sine, plus white noise
    t = np.arange(log.m) * 0.01
    a = np.sin(2 * np.pi * t / 0.8)[:, None, None]
    g = np.random.default_rng(1)
    sd = np.concatenate([np.full(3, 1e-3 * sc.L), np.full(3, 1e-3)])
    base = np.concatenate([log.tip_lin_vel, log.tip_ang_vel], axis=-1)[:1]  # one configuration, one relative motion
    V = a * base + g.normal(size=(log.m, 3, 6)) * sd
    R = np.repeat(log.tip_rot[:1], log.m, axis=0)
    p = np.repeat(log.tip_pos[:1], log.m, axis=0)
    lg = FingertipLog(t, p, R, V[..., :3], V[..., 3:], log.finger_names)
    res = identify(lg, sc)
    assert res.report.noise_source == "estimated" and res.outcome is not Outcome.MODEL_MISFIT
    assert 0.5 < res.report.fit_ratio < 2
    # non-rigid: one tip's velocity gets a smooth extra part no rigid object explains (white, it would be noise)
    Vb = V.copy()
    Vb[:, 0, :3] += 0.05 * sc.L * np.cos(2 * np.pi * t / 0.5)[:, None] * np.array([0.6, 0.0, 0.8])
    res = identify(FingertipLog(t, p, R, Vb[..., :3], Vb[..., 3:], log.finger_names), sc)
    assert res.outcome is Outcome.MODEL_MISFIT and res.report.fit_ratio > 10 and not res.identifiable.any()
    # the radius in metres also makes the default weighting's length scale 1000 times too large, which
    # hides the linear residuals: then the fit is at the noise, but nothing is claimed
    res = identify(lg, scene(3, "rolling_twist", [Sphere(12.0)] * 3))
    assert res.outcome is Outcome.MODEL_MISFIT or not res.identifiable.any()


def _one_finger_moving(sc, seed, noise):
    """A grasp where only finger 0 moves relative to the object (the others are rigid with it), plus noise."""
    from kincontact.contact import free_basis

    log, tr = synthetic_log(sc, m=50, rng=seed, rigid=True)
    V = log.twists.copy()
    g = np.random.default_rng(seed + 999)
    for j in range(log.m):
        d = tr["contact_point_world"][j, 0] - log.tip_pos[j, 0]
        Psi = free_basis(sc.contact_types[0], d, tr["normal_world"][j, 0])
        V[j, 0] -= Psi @ g.normal(scale=0.3, size=Psi.shape[-1])
    sd = np.concatenate([np.full(3, noise * sc.L), np.full(3, noise)])
    V = V + g.normal(size=V.shape) * sd
    cov = np.broadcast_to(np.diag(sd**2), (log.m, sc.n, 6, 6))
    return FingertipLog(log.t, log.tip_pos, log.tip_rot, V[..., :3], V[..., 3:], log.finger_names, cov), tr


def test_noise_alone_identifies_nothing():
    """A rigid grasp with 1e-3 noise: any contact explains the data; the fitted relative motion is noise, so
    no contact is identifiable (it used to be 'identifiable' 5-22 mm off). One moving finger: only it is."""
    sc = scene(3, "rolling_twist", [Sphere(0.012)] * 3)
    for seed in range(6):
        log, tr = synthetic_log(sc, m=50, rng=seed, rigid=True, noise=1e-3)
        res = identify(log, sc)
        assert not res.identifiable.any(), (seed, res.summary())
        assert np.all(res.report.motion_snr < 1.6)
        log, tr = _one_finger_moving(sc, seed, 1e-3)
        res = identify(log, sc)
        assert res.identifiable.tolist() == [True, False, False], (seed, res.summary())
        assert err(res, tr)[0] < 1e-4 and res.report.motion_snr[0] > 10


@pytest.mark.parametrize("known", [True, False])
def test_coverage_over_seeds_with_noise(known):
    """20 seeds, 1e-3 noise, cold start: the truth inside the reported 95 % region (χ² with 2 dof in the
    tangent plane) in 85-99 % of the contacts, whether the noise level is given or not; and no contact is
    claimed identifiable while more than 3 of its standard deviations off."""
    from scipy.stats import chi2 as chi2_dist

    sc = scene(3, "rolling_twist", [Sphere(0.012)] * 3)
    inside, total = 0, 0
    for seed in range(100, 120):
        log, tr = synthetic_log(sc, m=40, rng=seed, noise=1e-3, pose_spread=0.03)
        if not known:
            log = _strip_cov(log)
        res = identify(log, sc)
        for i in np.flatnonzero(res.identifiable):
            e = res.contact_point_tip[i] - tr["contact_point_tip"][i]
            d2 = e @ np.linalg.pinv(res.point_cov_tip[i], rcond=1e-8) @ e
            inside += d2 < chi2_dist.ppf(0.95, 2)
            total += 1
            assert d2 < 3.0**2 * 2 or np.linalg.norm(e) < 1e-4, (seed, i, d2)
    assert total >= 40
    assert 0.85 <= inside / total <= 0.99, inside / total


@pytest.mark.parametrize("types", ["rolling_twist", "rolling", "sliding", ("rolling", "rolling_twist", "sliding", "rolling")])
@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_normal_terms_equal_the_numpy_reference(monkeypatch, types, seed):
    """kernels_identify (cost, JᵀJ, Jᵀe; the solver's iterations and the landscape) == measure's numpy reference to
    1e-9 of each array's scale: every contact type and built-in surface, a batch of estimates, with and without
    derivatives; with a mask (samples with fewer fingers: a rank-deficient object twist) the cost."""
    from kincontact import kernels
    from kincontact.identify import normal_terms
    from kincontact.kernels_identify import prepare

    rng = np.random.default_rng(seed)
    n = 4 if isinstance(types, tuple) else 4 + seed
    sc = Scene(tuple("abcde"[:n]), [TIPS[k] for k in rng.permutation(5)[:n]], types)
    log, tr = synthetic_log(sc, m=9, rng=seed, noise=0.01)
    # seed 0 a full covariance (the kernel's general path), seed 1 the default weighting (its diagonal path)
    L = rng.normal(size=(log.m, n, 6, 6)) * 0.1 + np.eye(6)
    D = np.array([sc.L] * 3 + [1.0] * 3)
    cov = np.einsum("...ij,...kj->...ik", L, L) * np.outer(D, D) * 1e-4
    full = FingertipLog(log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names, cov)
    pb = Problem.from_log(full if seed == 0 else _strip_cov(log), sc)
    assert prepare(pb).diag is (seed == 1)
    s = retract(np.repeat(tr["s"][None], 5, 0), rng.normal(scale=0.4, size=(5, n, 2)))
    mask = (rng.random((pb.m, n)) > 0.3).astype(float)
    mask[0] = 0.0
    for p, derivatives in ((pb, True), (pb.weighted(mask=mask), False)):
        monkeypatch.setenv(kernels.ENV, "numba")
        a = normal_terms(p, s, derivatives)
        monkeypatch.setenv(kernels.ENV, "numpy")
        b = normal_terms(p, s, derivatives)
        for x, y in zip(a, b):
            if y is None:
                continue
            assert np.abs(x - y).max() <= 1e-9 * np.abs(y).max(), np.abs(x - y).max() / np.abs(y).max()


def _with_full_cov(log: FingertipLog, sc: Scene, seed: int) -> FingertipLog:
    """``log`` with a random full twist covariance per sample and finger (the kernels' non-diagonal W path)."""
    L = np.random.default_rng(seed).normal(size=(log.m, sc.n, 6, 6)) * 0.1 + np.eye(6)
    D = np.array([sc.L] * 3 + [1.0] * 3)
    cov = np.einsum("...ij,...kj->...ik", L, L) * np.outer(D, D) * 1e-4
    return FingertipLog(log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names, cov)


def test_compiled_fit_statistics_equal_the_numpy_code(monkeypatch):
    """The fit statistics of the goodness-of-fit and motion tests (hat diagonal, noise traces, fitted energies):
    compiled == numpy, all contact types, a full covariance; and a rank-deficient object twist (two fingers)."""
    from kincontact import kernels
    from kincontact.identify import _fit_operators  # pyright: ignore[reportPrivateUsage]  # the module's own helper under test
    from kincontact.kernels_identify import prepare

    mixed = ("rolling", "rolling_twist", "sliding", "rolling")
    for n, types, full in ((4, mixed, False), (4, mixed, True), (2, "rolling_twist", False)):
        sc = Scene(tuple("abcd"[:n]), TIPS[:n], types)
        log, tr = synthetic_log(sc, m=12, rng=n, noise=0.01)
        if full:  # a full covariance: the kernels' general (non-diagonal W) path
            log = _with_full_cov(log, sc, 5)
        pb = Problem.from_log(log, sc)
        assert prepare(pb).diag is not full
        ev = evaluate(pb, tr["s"][None], exact_rank=True)
        Hp = pinv_sym(ev.Hf[0].sum(axis=1))[0]
        monkeypatch.setenv(kernels.ENV, "numba")
        a = _fit_operators(pb, ev, Hp)
        a2 = _fit_operators(pb, ev, Hp, hat=False)
        monkeypatch.setenv(kernels.ENV, "numpy")
        b = _fit_operators(pb, ev, Hp)
        for x, y in zip(a, b):
            assert np.abs(x - y).max() <= 1e-9 * np.abs(y).max()
        assert np.all((b[0] > -1e-12) & (b[0] < 1 + 1e-12))  # a hat matrix's diagonal lies in [0, 1]
        assert not a2[0].any() and np.array_equal(a2[1], a[1]) and np.array_equal(a2[2], a[2])  # without the hat diagonal


@pytest.mark.parametrize(
    "x_params, y_params", [(((0, 1),), None), (((0, 0), (2, 1)), ((0, 1),)), (((1, 0),), ((3, 0), (3, 1)))]
)
def test_landscape_compiled_grid_equals_the_numpy_reference(monkeypatch, x_params, y_params):
    """The landscape's compiled grid (per-finger terms once per grid column/row, summed per point) == the numpy
    reference at every point, for fingers on x, on y, on both and on neither; the grid's minimum is the truth."""
    from kincontact import kernels
    from kincontact.landscape import landscape

    sc = Scene(tuple("abcd"), TIPS[:4], ("rolling_twist", "rolling", "rolling_twist", "sliding"))
    log, tr = synthetic_log(sc, m=5, rng=2, noise=0.0)
    out = {}
    for kern in ("numba", "numpy"):
        monkeypatch.setenv(kernels.ENV, kern)
        out[kern] = landscape(log, sc, tr["u"], x_params=x_params, y_params=y_params, span=0.3, resolution=9, chunk=20)
    a, b = out["numba"].L, out["numpy"].L
    assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max()
    assert a[4, 4] <= 1e-20 * np.abs(b).max() and a.min() == a[4, 4]  # the centre (the truth) fits exactly


def test_whitening_of_diagonal_covariances_equals_the_general_path():
    """measure.whitening's shortcut for diagonal covariances (no LAPACK) gives the general path's numbers, floor
    included (a zero variance: a finger with fewer than six joints), and refuses a negative variance."""
    from kincontact import measure

    sc = scene(3)
    rng = np.random.default_rng(0)
    C = np.zeros((20, 3, 6, 6))
    k = np.arange(6)
    C[..., k, k] = rng.uniform(1e-8, 1e-2, size=(20, 3, 6))
    C[..., 2, 2] = 0.0
    D = np.array([sc.L] * 3 + [1.0] * 3)
    Cn = C / D[:, None] / D[None, :]
    Cn = Cn + (measure.COV_FLOOR * np.linalg.eigvalsh(Cn)[..., -1])[..., None, None] * np.eye(6)
    np.testing.assert_array_equal(measure.whitening(sc, 20, 3, C), np.linalg.inv(np.linalg.cholesky(Cn)) / D[None, :])
    C[3, 1, 4, 4] = -1.0
    with pytest.raises(InputError, match="positive semidefinite"):
        measure.whitening(sc, 20, 3, C)


@pytest.mark.parametrize("n, types", [(4, ("rolling", "rolling_twist", "sliding", "rolling")), (2, "rolling_twist"), (3, "sliding")])
def test_compiled_final_evaluation_equals_the_exact_rank_reference(monkeypatch, n, types):
    """The result's evaluation (compiled, rank-revealing object-twist step) == measure.evaluate(exact_rank=True)'s
    numpy reference: cost, JᵀJ, Jᵀe, object twists, contact velocities, points, normals, ranks, and H⁺; also with
    a rank-deficient object twist (two fingers rolling with twist) and a flat cost (three sliding fingers: the
    derivatives are round-off there and only the rest is compared)."""
    from kincontact import kernels
    from kincontact.identify import _final_evaluation  # pyright: ignore[reportPrivateUsage]  # the module's own helper under test

    sc = Scene(tuple("abcd"[:n]), TIPS[:n], types)
    log, tr = synthetic_log(sc, m=10, rng=n + 7, noise=0.01)
    pb = Problem.from_log(log, sc)
    s = retract(tr["s"][None], np.random.default_rng(n).normal(scale=0.2, size=(1, n, 2)))[0]
    monkeypatch.setenv(kernels.ENV, "numba")
    a, Ha, wa = _final_evaluation(pb, s)
    monkeypatch.setenv(kernels.ENV, "numpy")
    b, Hb, wb = _final_evaluation(pb, s)
    flat = types == "sliding"
    pairs = [(a.cost, b.cost), (a.V, b.V), (a.d, b.d), (a.normal, b.normal), (a.c_tip, b.c_tip), (a.dc_tip, b.dc_tip), (Ha, Hb), (wa, wb)]
    pairs += list(zip([w[0] for w in a.w], [w[0] for w in b.w]))
    if not flat:
        pairs += [(a.JtJ, b.JtJ), (a.Jte, b.Jte)]
    for x, y in pairs:
        assert np.abs(x - y).max() <= 1e-9 * max(np.abs(y).max(), 1e-300)
    np.testing.assert_array_equal(a.rank, b.rank)
    if n == 2:
        assert np.all(a.rank == 5)


@pytest.mark.parametrize("n, types", [(4, ("rolling", "rolling_twist", "sliding", "rolling")), (3, "rolling_twist")])
def test_compiled_contact_velocities_and_reused_jacobian_equal_the_reference(monkeypatch, n, types):
    """The result's contact velocities (compiled kernel; one Gauss frame per distinct surface; a contact at the apex,
    where the frame is the identity) == the numpy code, every contact type; and the final evaluation that takes the
    solver's JᵀJ (full rank: not recomputed) equals the one that recomputes it, while a rank-deficient object twist
    (two fingers rolling with twist) recomputes it."""
    from kincontact import kernels
    from kincontact.identify import _contact_velocities, _final_evaluation  # pyright: ignore[reportPrivateUsage]  # own helpers

    sc = Scene(tuple("abcd"[:n]), [TIPS[0], TIPS[1], TIPS[0], TIPS[2]][:n], types)
    log, tr = synthetic_log(sc, m=15, rng=n, noise=0.01)
    pb = Problem.from_log(log, sc)
    s = tr["s"].copy()
    s[1] = [0.0, 0.0, 1.0]
    monkeypatch.setenv(kernels.ENV, "numba")
    ev, Hp, _ = _final_evaluation(pb, s)
    a = _contact_velocities(pb, ev, s)
    ev2, Hp2, _ = _final_evaluation(pb, s, JtJ=ev.JtJ[0] * 2.0)  # a marked JᵀJ: taken as given where every rank is full
    assert np.all(ev.rank == 6) and ev2.Jte is None and np.array_equal(ev2.JtJ[0], 2.0 * ev.JtJ[0])
    for x, y in ((ev2.cost, ev.cost), (ev2.V, ev.V), (ev2.dc_tip, ev.dc_tip), (Hp2, Hp), (ev2.w[0], ev.w[0])):
        assert np.abs(x - y).max() <= 1e-12 * max(np.abs(y).max(), 1e-300)
    monkeypatch.setenv(kernels.ENV, "numpy")
    b = _contact_velocities(pb, ev, s)
    assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max() and np.abs(b).max() > 0
    assert np.all(np.isfinite(a[:, 1]))
    monkeypatch.setenv(kernels.ENV, "numba")
    sc2 = Scene(("a", "b"), TIPS[:2], "rolling_twist")
    log2, tr2 = synthetic_log(sc2, m=8, rng=1, noise=0.01)
    pb2 = Problem.from_log(log2, sc2)
    ref, _, _ = _final_evaluation(pb2, tr2["s"])
    got, _, _ = _final_evaluation(pb2, tr2["s"], JtJ=np.zeros((4, 4)))
    assert np.all(ref.rank == 5) and got.Jte is not None and np.array_equal(got.JtJ, ref.JtJ)


MIXED4 = ("rolling", "rolling_twist", "sliding", "rolling")


@pytest.mark.parametrize("n, types, full", [(4, MIXED4, False), (4, MIXED4, True), (2, "rolling_twist", False), (3, "rolling", False)])
def test_compiled_sample_singular_values_and_determined_directions_equal_the_numpy_code(monkeypatch, n, types, full):
    """The identifiability report's per-sample singular values (compiled: the samples' Jacobians from the final
    evaluation, pivoted QR and Jacobi) == the numpy code's (measure.evaluate's full Jacobian, LAPACK's SVD), relative to
    the largest, small ones included; all contact types, a full covariance, a rank-deficient object twist (two
    fingers); the early stop keeps the largest count above a tolerance. And what a spectrum determines (compiled)
    == the numpy code: a null direction, one too weak for the point bound, the contacts they move, the covariances
    over the rest, a contact at the pole (chart covariance NaN) included."""
    from kincontact import kernels
    from kincontact.identify import _determined, _final_evaluation, _sample_singular_values  # pyright: ignore[reportPrivateUsage]  # own helpers
    from kincontact.kernels_identify import prepare

    sc = Scene(tuple("abcd"[:n]), TIPS[:n], types)
    log, tr = synthetic_log(sc, m=12, rng=n + 3, noise=0.01)
    if full:  # a full covariance: the kernels' general (non-diagonal W) path
        log = _with_full_cov(log, sc, 6)
    pb = Problem.from_log(log, sc)
    prep = prepare(pb)
    assert prep.diag is not full
    s = retract(tr["s"][None], np.random.default_rng(n).normal(scale=0.1, size=(1, n, 2)))[0]
    pick = np.array([0, 3, 7, 11])
    out = {}
    for kern in ("numba", "numpy"):
        monkeypatch.setenv(kernels.ENV, kern)
        ev, Hp, w = _final_evaluation(pb, s, prep)
        sv, _ = _sample_singular_values(pb, ev, Hp, w, s, pick, prep)
        Q = np.linalg.qr(np.random.default_rng(1).normal(size=(2 * n, 2 * n)))[0]
        lam = np.geomspace(1.0, 1e-6, 2 * n)
        lam[-1] = 1e-14  # null
        s_pole = s.copy()
        s_pole[0] = [0.0, 0.0, 1.0]
        sizes = np.array([sf.size for sf in sc.surfaces])
        # sigma2 such that the second-smallest curvature's point motion crosses the bound, the others not
        pn = np.linalg.norm(np.einsum("nij,njk->nik", ev.dc_tip[0], Q.reshape(n, 2, 2 * n)), axis=1)  # (n, 2n)
        sigma2 = (0.25 * sizes.min() / pn[:, -2].max()) ** 2 * lam[-2] * 1.5
        out[kern] = (sv, *_determined(Q, lam, sigma2, ev.dc_tip[0], sizes, 1e-12, 0.25, s_pole, prep))
        if kern == "numba":  # stopping early keeps the largest count above the tolerance
            tol = 1e-7 * np.sqrt(pb.energy / pb.m)
            early, most = _sample_singular_values(pb, ev, Hp, w, s, pick, prep, tol)
            assert most == np.max(np.sum(early > tol, axis=-1)) == np.max(np.sum(sv > tol, axis=-1)) > 0
    (a, ia, da, pa, ua), (b, ib, db, pb_, ub) = out["numba"], out["numpy"]
    assert a.shape == b.shape == (4, 2 * n)
    assert np.abs(a - b).max() <= 1e-9 * b.max()
    np.testing.assert_array_equal(ia, ib)
    assert da.shape == db.shape and da.shape[0] >= 2 and np.abs(da - db).max() <= 1e-12
    assert np.abs(pa - pb_).max() <= 1e-12 * np.abs(pb_).max()
    np.testing.assert_array_equal(np.isnan(ua), np.isnan(ub))
    assert np.isnan(ua[0]).all() and not np.isnan(ua[1:]).any()
    assert np.abs(ua[1:] - ub[1:]).max() <= 1e-12 * np.abs(ub[1:]).max()


def test_compiled_high_frequency_noise_equals_noise_hf_noise_std():
    """The goodness-of-fit test's noise estimate without a given covariance (compiled) gives noise.hf_noise_std's
    numbers exactly: too few samples for the highest orders, a smooth signal plus noise, a column with a NaN."""
    from kincontact.kernels_identify import hf_noise_kernel
    from kincontact.noise import hf_noise_std

    rng = np.random.default_rng(3)
    for m in (9, 11, 12, 40, 301):
        x = np.cumsum(rng.normal(size=(m, 7)), axis=0) * 0.01 + rng.normal(size=(m, 7)) * 1e-3
        x[m // 2, 3] = np.nan
        np.testing.assert_array_equal(hf_noise_kernel(x, np.array([2, 3, 4])), hf_noise_std(x))


def test_round_off_ties_are_broken_by_the_start_not_by_round_off(monkeypatch):
    """A sliding contact and its antipode fit equally well (to round-off): the result does not let round-off choose
    (compiled and numpy kernels give the same answer) but takes the one nearer the start (the cold start's facing
    guess, here the true side) and reports the other as an alternative, the finger not identifiable."""
    from kincontact import kernels

    sc = Scene(tuple("abcd"), TIPS[:3] + [Sphere(0.010)], ("rolling", "rolling_twist", "sliding", "rolling"))
    log, tr = synthetic_log(sc, m=200, rng=5, noise=0.002)
    res = {}
    for kern in ("numba", "numpy"):
        monkeypatch.setenv(kernels.ENV, kern)
        res[kern] = identify(log, sc)
    a, b = res["numba"], res["numpy"]
    assert a.report.alternatives and not a.identifiable[2] and a.identifiable[[0, 1, 3]].all()
    assert abs(a.report.alternatives[0].cost - a.cost) <= 1e-12 * a.cost
    np.testing.assert_allclose(a.contact_point_tip, b.contact_point_tip, rtol=0, atol=1e-12)
    assert err(a, tr)[2] < 1e-3
