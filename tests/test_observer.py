"""The online observer: convergence on sphere and box, streaming = batch, lost contacts flagged, bad input."""

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.logs import FingertipLog
from kincontact.observer import Observer, ObserverOptions, observe
from kincontact.sim.simulate import box_scenario, paper_scenario
from kincontact.solver import Status


@pytest.fixture(scope="module")
def sphere_run():
    sim = paper_scenario(t_end=8.0, progress=False)
    return sim.fingertip_log, sim.scene(), sim.truth


@pytest.fixture(scope="module")
def box_run():
    sim = box_scenario(t_end=6.0, progress=False)
    return sim.fingertip_log, sim.scene(), sim.truth


def _err_mm(res, tr):
    return np.linalg.norm(res.contact_point_tip - tr["contact_point_tip"], axis=-1) * 1e3


def test_converges_on_a_sphere_from_the_papers_initial_error(sphere_run):
    log, sc, tr = sphere_run
    u0 = tr["u"][0].copy()
    u0[1, 1] = np.deg2rad(33.0)
    res = observe(log, sc, u0=u0)
    e = _err_mm(res, tr)
    assert e[0, 1] > 0.4  # started 3 degrees off (0.5 mm on a 10 mm tip)
    late = log.t >= 4.0
    assert np.median(e[late]) < 0.05 and e[late].max() < 0.3
    assert res.consistent.all()
    # the estimated object curvature approaches the sphere's (1 / 35 mm)
    assert np.all(np.abs(res.curvature[-1, 1:] - 1 / 0.035) < 8.0)
    # the paper's plane model is worse than the curvature estimate on a curved object
    plane = observe(log, sc, u0=u0, options=ObserverOptions(estimate_curvature=False, rolling_rate_uncertainty=0.3))
    assert np.median(_err_mm(plane, tr)[late]) > 2 * np.median(e[late])


def test_converges_on_a_box(box_run):
    log, sc, tr = box_run
    u0 = tr["u"][0] + np.deg2rad([[4.0, -4.0], [-3.0, 3.0], [3.0, 4.0]])
    res = observe(log, sc, u0=u0)
    e = _err_mm(res, tr)
    assert e[0].max() > 0.4
    late = log.t >= 3.0
    assert np.median(e[late]) < 0.1
    assert np.all(res.curvature[-1] < 15.0)  # flat faces: curvature stays small


def test_streaming_equals_batch(sphere_run):
    log, sc, tr = sphere_run
    log = log.slice(slice(0, 60))
    res = observe(log, sc, u0=tr["u"][0])
    assert not res.init["undetermined"].any()  # observe's marking (kincontact.convexity) changed nothing here
    ob = Observer(sc, tr["u"][0])
    for j in range(log.m):
        e = ob.update(log.t[j], log.tip_rot[j], log.tip_pos[j], log.twists[j])
        np.testing.assert_array_equal(e.contact_point_tip, res.contact_point_tip[j])
        np.testing.assert_array_equal(e.point_cov_tip, res.point_cov_tip[j])
        np.testing.assert_array_equal(e.consistent, res.consistent[j])
        np.testing.assert_array_equal(e.object_ang_vel, res.object_ang_vel[j])


def test_a_lifted_finger_is_flagged_and_the_others_keep_tracking(sphere_run):
    log, sc, tr = sphere_run
    lin = log.tip_lin_vel.copy()
    lifted = (log.t >= 5.0) & (log.t < 6.0)
    # the middle finger moves away along its contact normal (it lifts off); the others keep contact
    lin[lifted, 2] += 0.01 * tr["normal_world"][lifted, 2]
    bad_log = FingertipLog(log.t, log.tip_pos, log.tip_rot, lin, log.tip_ang_vel, log.finger_names)
    res = observe(bad_log, sc, u0=tr["u"][0])
    assert res.consistent[~lifted].mean() > 0.98
    assert (~res.consistent[lifted, 2]).mean() > 0.9
    assert res.consistent[lifted, :2].mean() > 0.9
    e = _err_mm(res, tr)
    assert e[lifted, :2].max() < 0.3


def test_no_motion_gives_no_nan_and_bad_input_is_refused(sphere_run):
    log, sc, tr = sphere_run
    ob = Observer(sc, tr["u"][0])
    z = np.zeros((3, 6))
    e = ob.update(0.0, log.tip_rot[0], log.tip_pos[0], z)
    assert np.all(np.isfinite(e.contact_point_tip)) and e.consistent.all()
    with pytest.raises(InputError, match="time must increase"):
        ob.update(0.0, log.tip_rot[0], log.tip_pos[0], z)
    with pytest.raises(InputError, match="twists"):
        ob.update(1.0, log.tip_rot[0], log.tip_pos[0], np.zeros((2, 6)))
    with pytest.raises(InputError, match="not a rotation"):
        ob.update(1.0, 2 * log.tip_rot[0], log.tip_pos[0], z)
    with pytest.raises(InputError, match="initial estimate"):
        Observer(sc)
    with pytest.raises(InputError, match="finger count"):
        observe(log.select([0, 1]), sc, u0=tr["u"][0])


def test_cold_start_from_batch_identification(sphere_run, box_run):
    log, sc, tr = sphere_run
    res = observe(log, sc)
    assert "batch identification" in res.init["how"]
    assert np.all(np.isfinite(res.contact_point_tip))
    assert np.median(_err_mm(res, tr)[log.t >= 7.5]) < 0.1  # the target after the first segment
    # the box's first second is a rotation about one axis: the start lengthens its window until the
    # contacts are determined (kincontact.start) and starts there
    log, sc, tr = box_run
    res = observe(log, sc)
    assert res.init["window"] > 40 and res.init["determined"].all()
    assert _err_mm(res, tr)[0].max() < 0.05


# ---- the compiled cycle (kincontact.observer_kernels) against the numpy reference -----------------------
_FIELDS = ("s", "u", "contact_point_tip", "contact_point_world", "normal_world", "point_cov_tip", "object_lin_vel",
           "object_ang_vel", "curvature", "chi2", "sigma2")


def _run(monkeypatch, backend, sc, log, u0, opt, use_cov, lift=None, evaluations=None):
    monkeypatch.setenv("KINCONTACT_KERNELS", backend)
    ob = Observer(sc, u0, options=opt)
    assert ob.is_compiled == (backend == "numba")
    if evaluations is not None:  # the reference cycle with the other backend's evaluations
        monkeypatch.setenv("KINCONTACT_KERNELS", evaluations)
    out = []
    for j in range(log.m):
        V = log.twists[j].copy()
        if lift is not None and lift[0] <= j < lift[1]:
            V[0, :3] += 0.02  # finger 0 moves off its contact: inconsistent, left out (the masked path)
        out.append(ob.update(log.t[j], log.tip_rot[j], log.tip_pos[j], V, log.twist_cov[j] if use_cov else None))
    return out


def _stack(run, k):
    return np.array([np.asarray(getattr(e, k), dtype=float) for e in run])


@pytest.mark.parametrize(
    "contact, surfaces, use_cov, opt, lift",
    [
        ("rolling_twist", "four", True, ObserverOptions(), (12, 22)),
        ("rolling", "mixed", False, ObserverOptions(), None),
        ("sliding", "mixed", True, ObserverOptions(shared_curvature=True), None),
        ("rolling_twist", "four", False, ObserverOptions(estimate_curvature=False, object_curvature=20.0), (10, 18)),
    ],
)
def test_compiled_cycle_equals_the_numpy_reference(monkeypatch, contact, surfaces, use_cov, opt, lift):
    """30 cycles compiled and numpy on random scenes (all contact types, sphere / ellipsoid / capsule).

    Each field agrees to 1e-9 (relative, or absolute at 1e-9 of the field's size over the run) -- or, where
    the problem itself is less well conditioned, to 10x the spread of the reference between its numpy and its
    compiled evaluations (a finger left out keeps an unobserved contact, whose tiny step the reference takes
    ~1e-8 differently with either; sliding contacts determine the object twist less well)."""
    from kincontact.measure import Problem
    from kincontact.scene import Scene
    from kincontact.surfaces import Capsule, Ellipsoid, Sphere
    from kincontact.synthetic import synthetic_log

    surf = [Sphere(0.01), Ellipsoid([0.012, 0.009, 0.015]), Capsule(0.008, 0.01)]
    if surfaces == "four":
        surf = [*surf, Sphere(0.014)]
    sc = Scene.uniform(surf, contact)
    log, tr = synthetic_log(sc, m=30, rng=len(surf) + len(contact), noise=0.01)
    u0 = tr["u"] + np.deg2rad(3.0)
    a = _run(monkeypatch, "numba", sc, log, u0, opt, use_cov, lift)
    b = _run(monkeypatch, "numpy", sc, log, u0, opt, use_cov, lift)
    c = _run(monkeypatch, "numpy", sc, log, u0, opt, use_cov, lift, evaluations="numba")
    if lift is not None:
        assert not all(e.consistent.all() for e in b)  # the masked path was taken
    energy = np.array([Problem.from_arrays(log.tip_rot[j : j + 1], log.tip_pos[j : j + 1], log.twists[j : j + 1], sc,
                                           log.twist_cov[j : j + 1] if use_cov else None).energy for j in range(log.m)])
    sigma2 = _stack(b, "sigma2")
    for k in (*_FIELDS, "inconsistency"):
        x, y, z = _stack(a, k), _stack(b, k), _stack(c, k)
        # the consistency statistic is a difference of two costs of the size of the data energy (σ² units)
        size = energy / sigma2 if k == "inconsistency" else np.abs(y).max() + (1.0 if k == "curvature" else 0.0)
        size = np.reshape(size, (-1,) + (1,) * (y.ndim - 1))
        atol = np.maximum(1e-9 * size, 10 * np.abs(z - y).max())
        assert np.all(np.abs(x - y) <= 1e-9 * np.abs(y) + atol), (k, np.abs(x - y).max(), np.abs(z - y).max())
    for ea, eb in zip(a, b):
        for k in ("consistent", "in_contact", "iterations"):
            assert np.array_equal(getattr(ea, k), getattr(eb, k)), k
        # a step below step_tol whose cost change is at round-off level is accepted by one and rejected by the
        # other: both stop at the same point (checked above), with STEP_TOL or NO_IMPROVEMENT
        assert ea.status == eb.status or {ea.status, eb.status} == {Status.STEP_TOL, Status.NO_IMPROVEMENT}


def test_the_consistency_test_blames_the_most_inconsistent_finger_or_nobody():
    """Four fingers measuring the object twist directly (``z_i = V`` whitened, no free components); finger 0
    is off by ``d``. Its leave-one-out increase is the largest (0.75 |d|² against 0.083 |d|² for the others,
    which see its offset through the object twist). With its own motion large (the increase below
    ``min_inconsistency`` of its energy) nobody is flagged, not a lesser finger; with its motion small it is.
    The reference and the compiled test agree."""
    from scipy.stats import chi2 as chi2_dist

    from kincontact.observer_kernels import subset_costs_kernel
    from kincontact.presence import leave_one_out

    chi_tab = chi2_dist.ppf(1 - 1e-4, np.maximum(np.arange(64), 1))
    n, d = 4, 30.0
    V = np.array([1.0, -2.0, 0.5, 0.3, 0.0, 0.7])
    z = np.tile(V, (n, 1))
    z[0, 2] += d
    Hf = np.tile(np.eye(6), (n, 1, 1))
    gf, cf = z.copy(), np.sum(z**2, axis=1)
    nf = np.zeros(n, dtype=np.int64)
    for e0, flagged in ((1000.0 * d**2, [False] * 4), (d**2, [True, False, False, False])):
        energy = np.array([e0, d**2, d**2, d**2])
        bad, stat = leave_one_out(Hf, gf, cf, 1.0, energy, nf, chi_tab[1:], 0.01)
        np.testing.assert_allclose(stat, [0.75 * d**2] + [d**2 / 12] * 3, rtol=1e-9)
        assert list(bad) == flagged
        bad_c = subset_costs_kernel(Hf, gf, cf, np.ones(n, dtype=bool), nf, 1.0, energy, chi_tab, 0.01, 1e-11)[0]
        assert list(bad_c) == flagged


def test_compiled_consistency_test_equals_presence(monkeypatch):
    """The compiled leave-one-out and joining statistics (subset costs by pivoted elimination) against
    kincontact.presence (eigen-decomposition pseudo-inverses), with structural rank loss (two fingers)."""
    from scipy.stats import chi2 as chi2_dist

    from kincontact.measure import Problem, evaluate
    from kincontact.observer_kernels import subset_costs_kernel
    from kincontact.presence import join_statistics, leave_one_out
    from kincontact.scene import Scene
    from kincontact.surfaces import Capsule, Ellipsoid, Sphere
    from kincontact.synthetic import synthetic_log

    monkeypatch.setenv("KINCONTACT_KERNELS", "numpy")
    chi_tab = chi2_dist.ppf(1 - 1e-4, np.maximum(np.arange(64), 1))
    rng = np.random.default_rng(3)
    checked = 0
    for contact in ("rolling_twist", "rolling", "sliding"):
        sc = Scene.uniform([Sphere(0.01), Ellipsoid([0.012, 0.009, 0.015]), Capsule(0.008, 0.01), Sphere(0.013)], contact)
        log, tr = synthetic_log(sc, m=12, rng=rng, noise=0.01)
        pb = Problem.from_log(log, sc)
        s = tr["s"].copy()
        s[1] += 0.1  # a wrong contact on finger 1: large statistics too
        s /= np.linalg.norm(s, axis=-1, keepdims=True)
        ev = evaluate(pb, s[None])
        nf = np.array([ct.n_free for ct in sc.contact_types])
        for j in range(log.m):
            members = rng.random(4) < 0.8
            members[:2] = True
            Hf, gf, cf = ev.Hf[0, j], ev.gf[0, j], ev.cf[0, j]  # pyright: ignore[reportOptionalSubscript]
            energy = np.sum(pb.z[j] ** 2, axis=-1)
            bad, stat, a, dof = subset_costs_kernel(Hf, gf, cf, members, nf, 1.0, energy, chi_tab, 0.05, 1e-11)
            ii = np.flatnonzero(members)
            b_ref, s_ref = leave_one_out(Hf[ii], gf[ii], cf[ii], 1.0, energy[ii], nf[ii], chi_tab[1:], 0.05)
            assert np.array_equal(bad[ii], b_ref)
            tol = 1e-9 * cf.sum()
            np.testing.assert_allclose(stat[ii], s_ref, rtol=1e-9, atol=tol)
            good = members & ~bad
            a_ref, dof_ref = join_statistics(Hf, gf, cf, good, nf, 1.0)
            assert np.array_equal(dof, dof_ref)
            np.testing.assert_allclose(a, a_ref, rtol=1e-9, atol=tol)
            checked += int(b_ref.any()) + int((dof_ref > 0).any())
    assert checked > 10


def test_a_contact_started_on_the_far_side_of_its_tip_is_reported_impossible(sphere_run):
    """A contact no convex object can have is reported undetermined (kincontact.convexity), with a covariance
    of the tip's size, not as a point: here the first sample, before the consistency test takes the finger out."""
    from kincontact.surfaces import direction_from_params, params_from_direction

    log, sc, tr = sphere_run
    u0 = tr["u"][0].copy()
    u0[1] = params_from_direction(-direction_from_params(u0[1]))  # 20 mm off, behind the other tips
    res = observe(log.slice(slice(0, 20)), sc, u0=u0)
    imp, und = res.init["impossible"], res.init["undetermined"]
    assert imp[0].tolist() == [False, True, False] and und[0, 1]
    assert not res.in_contact[1:, 1].any() and not und[1:, 1].any()  # out of contact: nothing to mark
    w = np.linalg.eigvalsh(res.point_cov_tip[0, 1])
    assert w[1] >= sc.surfaces[1].size ** 2  # both tangent directions at least the tip's size squared
    off = observe(log.slice(slice(0, 20)), sc, u0=u0, options=ObserverOptions(convexity=None))
    assert not off.init["impossible"].any()
    np.testing.assert_array_equal(off.contact_point_tip, res.contact_point_tip)
