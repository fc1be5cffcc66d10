"""Cold start (kincontact.start): the rolling model over the first samples, its covariance, bad input."""

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.identify import Outcome, identify
from kincontact.sim.simulate import paper_scenario
from kincontact.start import StartOptions, cold_start, rolling_fit


@pytest.fixture(scope="module")
def paper_start():
    sim = paper_scenario(t_end=1.2, progress=False)
    return sim, sim.fingertip_log, sim.scene()


def test_rolling_model_explains_what_fixed_contacts_cannot(paper_start):
    """Noise-free rolling (paper scenario, first 40 samples): fixed contacts do not fit (the goodness-of-fit
    test says so); the rolling fit started at the truth with the sphere's curvature stays at the truth."""
    sim, log, sc = paper_start
    k = 40
    res = identify(log.slice(slice(0, k)), sc)
    assert res.outcome is Outcome.MODEL_MISFIT and not res.identifiable.any()
    s_true = sim.truth["s"][0]
    fit = rolling_fit(log, sc, np.arange(k), s_true[None], np.array([1 / 0.035]))
    c = np.stack([sf.point(fit["s"][i]) for i, sf in enumerate(sc.surfaces)])
    assert np.linalg.norm(c - sim.truth["contact_point_tip"][0], axis=-1).max() < 1e-4
    assert abs(fit["kappa"] - 1 / 0.035) < 5.0
    # and from zero curvature the fit is no better than that (the curvature is found, not assumed)
    fit0 = rolling_fit(log, sc, np.arange(k), s_true[None], np.array([0.0]))
    assert fit0["cost"] >= 0.5 * fit["cost"]


def test_cold_start_output_and_covariance(paper_start):
    """On 1.2 s of the paper scenario the start cannot grow its window far enough to pin every contact (the
    first segment turns the tips about one axis only): what it determines contains the truth, what it does
    not gets the large standard deviation, not the fit's."""
    from kincontact.start import _point_maps
    from kincontact.surfaces import direction_from_params

    sim, log, sc = paper_start
    u0, P0, info = cold_start(log, sc, 40, np.deg2rad(10.0))
    n = sc.n
    assert u0.shape == (n, 2) and P0.shape == (2 * n, 2 * n)
    np.testing.assert_allclose(P0, P0.T)
    big = StartOptions().undetermined_std ** 2
    lam = np.linalg.eigvalsh(P0)
    assert lam.min() > 0 and lam.max() <= big * (1 + 1e-9)
    assert "batch identification" in info["how"] and info["window"] == log.m and info["determined"].shape == (n,)
    s0 = direction_from_params(u0)
    E = _point_maps(s0, sc)
    c0 = np.stack([sf.point(s0[i]) for i, sf in enumerate(sc.surfaces)])
    for i in range(n):
        Pi = P0[2 * i : 2 * i + 2, 2 * i : 2 * i + 2]
        if info["determined"][i]:
            e = c0[i] - sim.truth["contact_point_tip"][0, i]
            C = E[i] @ Pi @ E[i].T
            assert e @ np.linalg.pinv(C, rcond=1e-10) @ e < 13.8  # χ²(2) 99.9 %
        else:
            assert np.trace(Pi) >= big
    assert not info["determined"].all()


def test_bad_input(paper_start):
    _, log, sc = paper_start
    with pytest.raises(InputError, match="window"):
        cold_start(log, sc, 1)
    with pytest.raises(InputError, match="prior_std"):
        cold_start(log, sc, 40, 0.0)
    with pytest.raises(InputError, match="finger count"):
        cold_start(log, sc.select([0, 1]), 40)
    with pytest.raises(InputError, match="FingertipLog"):
        cold_start(None, sc, 40)
    # options: each field by its type; angles positive, curvatures non-negative; no probes is allowed
    for kw, field in (({"misfit_ratio": -1.0}, "misfit_ratio"), ({"probe_angles": (0.6, -1.0)}, "probe_angles"),
                      ({"curvatures": (0.0, "x")}, "curvatures"), ({"n_seeds": 0}, "n_seeds")):
        with pytest.raises(InputError, match=field):
            StartOptions(**kw)
    assert StartOptions(probe_angles=()).probe_angles == ()


def test_a_listed_finger_that_does_not_touch_is_left_out_of_the_start(monkeypatch, paper_start):
    """When the fit with every finger in contact determines nothing, the start is fitted without each finger
    in turn; the one whose absence lets the others be determined starts out of contact (undetermined).
    The fits are stubbed (each real one costs seconds); the matrix's never-touching and late-touching cells
    are the end-to-end check."""
    import kincontact.start as start

    log, sc = paper_start[1:]
    k = [0, 1, 2, 0]
    big = type(log)(log.t, log.tip_pos[:, k], log.tip_rot[:, k], log.tip_lin_vel[:, k], log.tip_ang_vel[:, k], ("a", "b", "c", "d"))
    sc4 = type(sc)(("a", "b", "c", "d"), tuple(sc.surfaces) + (sc.surfaces[0],), "rolling_twist")
    calls = []

    def fit(lg, scene, window, prior_std, opt):
        calls.append((scene.finger_names, opt.max_growth))
        n = scene.n
        ok = scene.finger_names == ("a", "b", "d")  # only without c are the others determined
        u = np.full((n, 2), 0.1 * len(calls))
        info = {"how": "fit", "u": u, "window": 40 if ok else 640, "determined": np.full(n, ok), "cost_per_dof": 1.0}
        return u, np.eye(2 * n) * 1e-4, info

    monkeypatch.setattr(start, "_cold_start_all", fit)
    u0, P0, info = cold_start(big, sc4)
    assert calls[0] == (("a", "b", "c", "d"), StartOptions().max_growth)
    assert [c[0] for c in calls[1:]] == [("b", "c", "d"), ("a", "c", "d"), ("a", "b", "d"), ("a", "b", "c")]
    assert all(c[1] == StartOptions().subset_growth for c in calls[1:])
    assert info["out_at_start"] == ["c"] and list(info["determined"]) == [True, True, False, True]
    np.testing.assert_allclose(u0[[0, 1, 3]], 0.4)  # the subset fit's contacts
    np.testing.assert_allclose(P0[4:6, 4:6], np.eye(2) * StartOptions().undetermined_std**2)
    np.testing.assert_allclose(P0[:4, :4], np.eye(4) * 1e-4)
    # nothing is left out when every finger is determined with all in contact

    def all_fine(lg, scene, w, p, o):
        return np.zeros((scene.n, 2)), np.eye(2 * scene.n), {"determined": np.ones(scene.n, bool)}

    monkeypatch.setattr(start, "_cold_start_all", all_fine)
    assert "out_at_start" not in cold_start(big, sc4)[2]


def test_the_only_finger_without_which_the_model_fits_is_left_out(monkeypatch, paper_start):
    """When the fit with every finger does not fit the data at all, a finger whose absence lets the model fit
    the others starts out of contact even if the others stay undetermined (a grasp whose first motion pins
    little: the matrix's never-touching finger on tuning seed 10 was 18 mm off everywhere, started with it
    in); when two subsets fit, neither finger is named. The fits are stubbed."""
    import kincontact.start as start

    log, sc = paper_start[1:]
    k = [0, 1, 2, 0]
    big = type(log)(log.t, log.tip_pos[:, k], log.tip_rot[:, k], log.tip_lin_vel[:, k], log.tip_ang_vel[:, k], ("a", "b", "c", "d"))
    sc4 = type(sc)(("a", "b", "c", "d"), tuple(sc.surfaces) + (sc.surfaces[0],), "rolling_twist")

    def stub(fitting):
        def fit(lg, scene, window, prior_std, opt):
            n = scene.n
            misfit = scene.finger_names not in fitting
            det = np.array([not misfit and f == "a" for f in scene.finger_names])  # only a is pinned
            info = {"how": "fit", "u": np.zeros((n, 2)), "window": 160, "determined": det, "cost_per_dof": 300.0 if misfit else 1.0,
                    "misfit": misfit}
            return np.full((n, 2), 0.2), np.eye(2 * n) * 1e-4, info
        return fit

    monkeypatch.setattr(start, "_cold_start_all", stub([("a", "b", "d")]))
    u0, P0, info = cold_start(big, sc4)
    assert info["out_at_start"] == ["c"] and list(info["determined"]) == [True, False, False, False]
    assert "the only finger without which the model fits the others" in info["how"]
    np.testing.assert_allclose(P0[4:6, 4:6], np.eye(2) * StartOptions().undetermined_std**2)
    monkeypatch.setattr(start, "_cold_start_all", stub([("a", "b", "d"), ("a", "b", "c")]))
    assert "out_at_start" not in cold_start(big, sc4)[2]  # two explanations: neither finger is named


def test_the_fits_jacobian_is_the_derivative_of_the_rolling_residual(paper_start):
    """The start's Jacobian (the rollout's forward sensitivities mapped to the tangent coordinates of each ray
    direction and the curvature) against central differences of the rolled residual."""
    from kincontact.measure import retract
    from kincontact.start import _rolled, rolling_data

    sim, log, sc = paper_start
    n = sc.n
    idx = np.arange(0, 40, 4)
    data = rolling_data(log, sc, 40)
    s = retract(sim.truth["s"][0], np.random.default_rng(1).normal(scale=0.1, size=(n, 2)))
    kap = 25.0
    r, J = _rolled(data, idx, s, kap)
    h = 1e-6
    Jfd = np.empty_like(J)
    for k in range(2 * n):
        d = np.zeros((n, 2))
        d.reshape(-1)[k] = h
        Jfd[:, k] = (_rolled(data, idx, retract(s, d), kap, False)[0] - _rolled(data, idx, retract(s, -d), kap, False)[0]) / (2 * h)
    hk = 1e-3
    Jfd[:, -1] = (_rolled(data, idx, s, kap + hk, False)[0] - _rolled(data, idx, s, kap - hk, False)[0]) / (2 * hk)
    np.testing.assert_allclose(J, Jfd, rtol=1e-5, atol=1e-6 * np.abs(Jfd).max())
    assert np.abs(J[:, -1]).max() > 0  # the curvature moves the residual (a sample-0 only test would not see it)


def test_the_window_stops_growing_where_the_samples_stop_fitting(paper_start):
    """A finger whose motion stops following the object part-way (here from sample 25 it also moves 20 mm/s
    along its normal: a lift-off, a lost contact) makes the longer windows misfit by orders of magnitude;
    the start keeps the last window that fits and says so, instead of fitting contacts to samples the model
    cannot explain. Without the lift the same start grows on (the rule costs nothing where the model holds)."""
    sim, log, sc = paper_start
    lv = log.tip_lin_vel.copy()
    lv[25:, 1] += 0.02 * sim.truth["normal_world"][25:, 1]
    bad = type(log)(log.t, log.tip_pos, log.tip_rot, lv, log.tip_ang_vel, log.finger_names)
    u0, P0, info = cold_start(bad, sc, 10, np.deg2rad(10.0))
    assert info["window"] <= 25 and "do not fit" in info["how"] and not info["misfit"]
    _, _, ok = cold_start(log, sc, 10, np.deg2rad(10.0))
    assert ok["window"] > 25 and "do not fit" not in ok["how"]


def test_a_misfit_that_grows_gradually_stops_the_window_too(paper_start):
    """A finger drifting off its contact ever faster (a normal velocity growing from sample 2) raises the cost
    per degree of freedom less than tenfold at each doubling of the window (0.3, 2.9, 21 with the given noise)
    but past ten times what that noise explains: the window stops there as for a sudden misfit, instead of
    growing on and fitting contacts to samples the model cannot explain."""
    sim, log, sc = paper_start
    lv = log.tip_lin_vel.copy()
    lv[:, 1] += 0.005 * np.clip(log.t - log.t[2], 0, None)[:, None] * sim.truth["normal_world"][:, 1]
    cov = np.broadcast_to(np.eye(6) * 1e-8, (log.m, sc.n, 6, 6)).copy()
    bad = type(log)(log.t, log.tip_pos, log.tip_rot, lv, log.tip_ang_vel, log.finger_names, cov)
    _, _, info = cold_start(bad, sc, 10, np.deg2rad(10.0))
    assert info["window"] == 20 and "do not fit" in info["how"] and not info["misfit"]


def test_a_first_window_that_misfits_determines_nothing(paper_start):
    """With a twist covariance given, a first window whose cost is far above what that noise explains (one
    finger's twists scrambled from the start: it does not touch) is a misfit: no finger is taken as
    determined from it, all get the undetermined standard deviation."""
    sim, log, sc = paper_start
    rng = np.random.default_rng(3)
    lv = log.tip_lin_vel.copy()
    lv[:, 2] += rng.normal(scale=0.02, size=lv[:, 2].shape)
    cov = np.broadcast_to(np.eye(6) * 1e-8, (log.m, sc.n, 6, 6)).copy()
    bad = type(log)(log.t, log.tip_pos, log.tip_rot, lv, log.tip_ang_vel, log.finger_names, cov)
    u0, P0, info = cold_start(bad, sc, 40, np.deg2rad(10.0))
    assert info["misfit"] and not info["determined"].any() and "does not fit" in info["how"]
    np.testing.assert_allclose(np.diag(P0), StartOptions().undetermined_std**2)


def test_probes_find_the_minimum_a_start_missed(paper_start):
    """From a fit that sits 0.6 rad off the truth on one finger (as if every start had missed the true
    minimum), the probes around it (one contact displaced at a time, everything refitted) find the true
    contacts, make them the best fit and keep the probed fits for the second-minimum test."""
    from kincontact.start import _probed, rolling_data
    from kincontact.surfaces import tangent_basis

    sim, log, sc = paper_start
    k = 40
    idx = np.arange(k)
    s_true = sim.truth["s"][0]
    E = tangent_basis(s_true)
    s_wrong = s_true.copy()
    s_wrong[1] = np.cos(0.6) * s_true[1] + np.sin(0.6) * E[1, :, 0]
    fit = rolling_fit(log, sc, idx, s_wrong[None], np.array([1 / 0.035]), max_iter=0)
    out = _probed(log, sc, idx, fit, StartOptions(), 0.0, rolling_data(log, sc, k))
    c = np.stack([sf.point(out["s"][i]) for i, sf in enumerate(sc.surfaces)])
    assert out["cost"] < 1e-3 * fit["cost"]
    assert np.linalg.norm(c - sim.truth["contact_point_tip"][0], axis=-1).max() < 1e-4
    assert len(out["costs"]) == 1 + sc.n * 4 * len(StartOptions().probe_angles)
