"""The moving-horizon estimator: recovery on simulated rolling, integrator order, causality, invariances,
lifted fingers, slip bursts, bad input."""

import numpy as np
import pytest
from scipy.stats import chi2

from kincontact.errors import InputError
from kincontact.logs import FingertipLog
from kincontact.sim.simulate import box_scenario, paper_scenario
from kincontact.solver import Status
from kincontact.window import WindowOptions, _Data, estimate_window


@pytest.fixture(scope="module")
def sphere_run():
    sim = paper_scenario(t_end=6.0, progress=False)
    return sim.fingertip_log, sim.scene(), sim.truth


def _err_mm(res, tr):
    return np.linalg.norm(res.contact_point_tip - tr["contact_point_tip"], axis=-1) * 1e3


def test_converges_on_a_sphere_and_finds_its_curvature(sphere_run):
    log, sc, tr = sphere_run
    u0 = tr["u"][0].copy()
    u0[1, 1] = np.deg2rad(33.0)  # the paper's initial error: 3 degrees (0.5 mm on the 10 mm tip)
    res = estimate_window(log, sc, u0=u0)
    e = _err_mm(res, tr)
    assert e[0, 1] > 0.4
    late = log.t >= 3.0
    # exact data: the started-off finger's error falls from 0.5 mm; the weakest direction of this motion
    # (about one axis per segment) converges slowly, the streaming observer is faster on exact data
    assert np.median(e[late]) < 0.2 and e[late].max() < 0.6
    assert np.all(np.abs(res.curvature[-1] - 1 / 0.035) < 3.0)  # one shared curvature, the sphere's
    assert res.consistent.all()
    # every fit's solver status is counted: one per fit (one every `stride` fit samples)
    st = res.init["fit_status"]
    opt = WindowOptions()
    fits = len(range(opt.min_samples - 1, log.m, opt.stride)) + ((log.m - opt.min_samples) % opt.stride != 0)
    assert sum(st.values()) == fits and set(st) <= {v.value for v in Status}
    # the reported covariance is of the right size: most errors inside 3 standard deviations
    sd = np.sqrt(np.trace(res.point_cov_tip, axis1=-2, axis2=-1))
    assert np.mean(e[late] * 1e-3 < 3 * sd[late] + 1e-5) > 0.8


def test_converges_on_a_box():
    sim = box_scenario(t_end=5.0, progress=False)
    log, sc, tr = sim.fingertip_log, sim.scene(), sim.truth
    u0 = tr["u"][0] + np.deg2rad([[4.0, -4.0], [-3.0, 3.0], [3.0, 4.0]])
    res = estimate_window(log, sc, u0=u0)
    e = _err_mm(res, tr)
    assert e[0].max() > 0.4
    late = log.t >= 2.5
    assert np.median(e[late]) < 0.05
    assert np.all(res.curvature[-1] < 5.0)  # flat faces


def test_the_window_integrator_is_second_order(sphere_run):
    """Carried from the true contacts through 1 s of samples, the contacts follow the truth; halving the
    sample rate multiplies the error by about four (Adams–Bashforth 2), not two (Euler)."""
    log, sc, tr = sphere_run
    d = _Data(log, sc)
    S = tr["s"]
    kap = np.full(sc.n, 1 / 0.035)
    errs = []
    for step in (1, 2):
        idx = np.arange(80, 121, step)
        ro = d.rollout(idx, S[idx[0]], kap)
        errs.append(np.abs(ro.s[-1] - S[idx[-1]]).max())
    assert errs[0] < 2e-4  # rad of ray direction: 2 µm on the 10 mm tip, after 1 s of rolling
    assert 2.8 < errs[1] / errs[0] < 6.0, errs


def test_estimates_are_causal(sphere_run):
    """Each estimate uses only the samples up to its own time: cutting the log off changes nothing before."""
    log, sc, tr = sphere_run
    opt = WindowOptions(fit_rate=40.0)
    part = log.slice(slice(0, 120))
    a = estimate_window(part, sc, u0=tr["u"][0], options=opt)
    b = estimate_window(log.slice(slice(0, 160)), sc, u0=tr["u"][0], options=opt)
    k = 115  # before the shorter log's last fit
    np.testing.assert_array_equal(a.contact_point_tip[:k], b.contact_point_tip[:k])
    np.testing.assert_array_equal(a.consistent[:k], b.consistent[:k])


def test_finger_order_and_world_frame_do_not_matter(sphere_run):
    log, sc, tr = sphere_run
    log = log.slice(slice(0, 100))
    ref = estimate_window(log, sc, u0=tr["u"][0])
    perm = [2, 0, 1]
    res = estimate_window(log.select(perm), sc.select(perm), u0=tr["u"][0][perm])
    np.testing.assert_allclose(res.contact_point_tip, ref.contact_point_tip[:, perm], atol=1e-9)
    # another world frame: rotate and shift every pose; LOCAL_WORLD_ALIGNED twists rotate with the axes
    from scipy.spatial.transform import Rotation

    Rw = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    moved = FingertipLog(
        log.t,
        log.tip_pos @ Rw.T + np.array([0.4, -0.2, 1.0]),
        Rw @ log.tip_rot,
        log.tip_lin_vel @ Rw.T,
        log.tip_ang_vel @ Rw.T,
        log.finger_names,
    )
    res = estimate_window(moved, sc, u0=tr["u"][0])
    np.testing.assert_allclose(res.contact_point_tip, ref.contact_point_tip, atol=1e-9)
    np.testing.assert_allclose(res.object_ang_vel, ref.object_ang_vel @ Rw.T, atol=1e-9)


def test_a_lifted_finger_is_flagged_and_the_others_keep_tracking(sphere_run):
    log, sc, tr = sphere_run
    lifted = (log.t >= 3.5) & (log.t < 4.5)
    # the middle finger moves away along its contact normal (it lifts off); the others keep contact
    bad_log = _pushed(log, 2, lifted, 0.01 * tr["normal_world"][lifted, 2])
    res = estimate_window(bad_log, sc, u0=tr["u"][0])
    checked = res.init["estimated"]
    assert (~res.consistent[lifted, 2]).mean() > 0.9
    assert res.consistent[lifted, :2].mean() > 0.9
    assert res.consistent[~lifted & checked].mean() > 0.97
    e = _err_mm(res, tr)
    assert e[lifted, :2].max() < 0.3


def test_a_finger_out_of_contact_leaves_the_window_fits_from_the_window_start(sphere_run):
    """The middle finger lifts off at 3 mm/s for 1 s. Once it has been out for a presence span its samples
    leave the fits back to the window's start (WindowOptions.remask_after), not only from the detection, and
    the others' contacts stay closer to the truth than without that; an unperturbed log has nothing to remask."""
    log, sc, tr = sphere_run
    t = log.t
    lifted = (t >= 3.5) & (t < 4.5)
    bad = _pushed(log, 2, lifted, 0.003 * tr["normal_world"][lifted, 2])
    on = estimate_window(bad, sc, u0=tr["u"][0])
    off = estimate_window(bad, sc, u0=tr["u"][0], options=WindowOptions(remask_after=None))
    assert on.init["remasked_samples"] > 0 and off.init["remasked_samples"] == 0
    after = t >= 3.5
    e_on, e_off = (np.median(_err_mm(r, tr)[after, :2]) for r in (on, off))
    assert e_on < 0.7 * e_off, (e_on, e_off)
    assert estimate_window(log, sc, u0=tr["u"][0]).init["remasked_samples"] == 0


def _pushed(log, finger: int, when, dv):
    """The log with the linear velocity ``dv`` (m/s, world) added to ``finger`` at the samples ``when``."""
    lin = log.tip_lin_vel.copy()
    lin[when, finger] += dv
    return FingertipLog(log.t, log.tip_pos, log.tip_rot, lin, log.tip_ang_vel, log.finger_names)


def _slipping(log, tr, finger: int, speed: float, t0: float = 3.0, t1: float = 3.15):
    """The log with ``finger`` slipping at ``speed`` m/s (tangential) between ``t0`` and ``t1``."""
    burst = (log.t >= t0) & (log.t < t1)
    tdir = np.cross(tr["normal_world"][burst, finger], [0.0, 0.0, 1.0])
    tdir /= np.linalg.norm(tdir, axis=-1, keepdims=True)
    return _pushed(log, finger, burst, speed * tdir), burst


def test_robust_weights_keep_a_slip_burst_from_moving_the_contacts(sphere_run):
    """A finger slips at 5 mm/s for 0.15 s. Without the robust weights (and without the consistency test,
    to isolate them) the burst drags all three contacts by millimetres; with them the burst's samples get
    weights near 0, most others (nearly) full weight, and the contacts stay within a fraction of a millimetre."""
    log, sc, tr = sphere_run
    log, tr = log.slice(slice(0, 181)), {k: tr[k][:181] for k in ("u", "contact_point_tip", "normal_world")}  # to 4.5 s
    bad, burst = _slipping(log, tr, 1, 0.005)
    after = log.t >= 3.15
    plain = estimate_window(bad, sc, u0=tr["u"][0], options=WindowOptions(robust_scale=None, check_consistency=False))
    assert np.median(_err_mm(plain, tr)[after]) > 1.0
    res = estimate_window(bad, sc, u0=tr["u"][0], options=WindowOptions(check_consistency=False))
    w = res.init["robust_weight"]
    assert w[burst].max() < 0.05
    assert np.median(w[~burst & res.init["estimated"]]) > 0.75
    assert np.median(_err_mm(res, tr)[after]) < 0.2
    # with the defaults the consistency test flags the slipping finger as well; the contacts stay put
    res = estimate_window(bad, sc, u0=tr["u"][0])
    assert (~res.consistent[burst, 1]).mean() > 0.5
    assert np.median(_err_mm(res, tr)[after]) < 0.2


def test_cold_start_and_bad_input(sphere_run):
    log, sc, tr = sphere_run
    short = log.slice(slice(0, 60))
    res = estimate_window(short, sc)
    assert "batch identification" in res.init["how"] and np.all(np.isfinite(res.contact_point_tip))
    with pytest.raises(InputError, match="u0"):
        estimate_window(short, sc, u0=np.zeros((2, 2)))
    with pytest.raises(InputError, match="s0"):
        estimate_window(short, sc, s0=np.zeros((3, 3)))
    with pytest.raises(InputError, match="window"):
        estimate_window(short, sc, u0=tr["u"][0], options=WindowOptions(window=0.0))
    with pytest.raises(InputError, match="robust_scale"):
        estimate_window(short, sc, u0=tr["u"][0], options=WindowOptions(robust_scale=-1.0))
    with pytest.raises(InputError, match="robust_span"):
        estimate_window(short, sc, u0=tr["u"][0], options=WindowOptions(robust_span=np.nan))
    with pytest.raises(InputError, match="stride"):
        estimate_window(short, sc, u0=tr["u"][0], options=WindowOptions(stride=0))
    with pytest.raises(InputError, match="finger count"):
        estimate_window(short.select([0, 1]), sc, u0=tr["u"][0])


def test_compiled_presence_path_equals_the_reference(monkeypatch, sphere_run):
    """The estimator with its per-sample consistency and presence tests compiled (kincontact.presence_kernels)
    and with the reference (kincontact.presence) gives the same verdicts and contacts, here with a finger
    that lifts off (left out, out of contact, back) and the robust weights and noise scale that follow
    from the tests' costs."""
    import kincontact.window as kw

    log, sc, tr = sphere_run
    lifted = (log.t >= 2.0) & (log.t < 2.6)
    lg = _pushed(log, 2, lifted, 0.01 * tr["normal_world"][lifted, 2]).slice(slice(0, int(np.searchsorted(log.t, 3.2))))
    # noisy twists: on exact data the consistent fingers' cost is round-off, which the two ways of computing
    # it (pivoted elimination, eigen-decomposition) do not share, and the robust weights scale by it
    rng = np.random.default_rng(0)
    lg = FingertipLog(lg.t, lg.tip_pos, lg.tip_rot, lg.tip_lin_vel + rng.normal(scale=1e-4, size=lg.tip_lin_vel.shape),
                      lg.tip_ang_vel + rng.normal(scale=1e-3, size=lg.tip_ang_vel.shape), lg.finger_names)
    # the lifted finger's samples leaving the fits after the fact (remask_after) restart the next fit far from
    # its minimum, where it stops at max_iter and round-off grows to ~6e-4 rad: the verdicts are compared with
    # the defaults, the numbers without that step
    def compiled_and_reference(opt):
        monkeypatch.undo()
        a = estimate_window(lg, sc, u0=tr["u"][0], options=opt)
        monkeypatch.setattr(kw, "backend", lambda: "numpy")  # the window's tests only: the rollout stays compiled
        return a, estimate_window(lg, sc, u0=tr["u"][0], options=opt)

    pairs = [compiled_and_reference(WindowOptions()), compiled_and_reference(WindowOptions(remask_after=None))]
    for a, b in pairs:
        assert (~a.in_contact[:, 2]).sum() > 5 and (~a.consistent[:, 2]).sum() > 5  # both verdicts exercised
        assert np.array_equal(a.in_contact, b.in_contact) and np.array_equal(a.consistent, b.consistent)
        assert a.init["remasked_samples"] == b.init["remasked_samples"]
    # the costs agree to round-off relative to the data energy (tests/test_presence.py); through the robust
    # weights that moves where a fit stops within its step tolerance (1e-5 rad): far below a micrometre
    a, b = pairs[-1]
    np.testing.assert_allclose(a.init["robust_weight"], b.init["robust_weight"], atol=1e-4)
    np.testing.assert_allclose(a.s, b.s, atol=1e-4)


def test_robust_weights_with_most_samples_left_out():
    """Samples whose fingers are all left out have zero residuals; when they are most of a window the
    typical inconsistency is the median of the others (it was 0, every weight went to 0 and the next
    re-weighting divided by it: a LinAlgError of the window fit on a reversed cylinder log)."""
    from kincontact.window import _window_weights

    rng = np.random.default_rng(3)
    E = rng.normal(size=(40, 6))
    E[:25] = 0.0  # left out
    w = _window_weights(E, 0, 2.0)
    assert np.all(np.isfinite(w)) and np.median(w[25:]) == 1.0
    E[30] *= 20.0  # a burst still loses its weight
    assert _window_weights(E, 0, 2.0)[30] < 0.05
    np.testing.assert_array_equal(_window_weights(np.zeros((10, 6)), 1, 2.0), np.ones(10))


def test_running_median_is_numpys_median_of_the_recent_values():
    from collections import deque

    from kincontact.window import _RunningMedian

    rng = np.random.default_rng(2)
    rm, ref = _RunningMedian(7), deque(maxlen=7)
    for x in np.r_[rng.normal(size=30), np.ones(10), rng.integers(0, 3, 20)]:  # ties too
        rm.append(x)
        ref.append(float(x))
        assert len(rm) == len(ref) and rm.median() == float(np.median(ref))


def test_a_finger_out_at_the_start_stays_out_of_the_first_fit(monkeypatch, sphere_run):
    """A fourth listed finger that moves freely and never touches, which the cold start names out of contact
    (stubbed here): it is reported out and kept out of the samples before the first presence verdict, so the
    first fit of the three touching fingers is the one without it. Left in (no ``out_at_start``), its free
    motion drags the others' first fit off."""
    import kincontact.window as window

    log, sc, tr = sphere_run
    k = [0, 1, 2, 0]
    wob = 0.05 * np.sin(2 * np.pi * 1.5 * log.t)[:, None] * np.array([1.0, 0.5, 0.2])
    lin = log.tip_lin_vel[:, k].copy()
    lin[:, 3] = wob
    pos = log.tip_pos[:, k].copy()
    pos[:, 3] += np.array([0.0, 0.0, 0.08])
    names = ("a", "b", "c", "d")
    log4 = FingertipLog(log.t, pos, log.tip_rot[:, k], lin, log.tip_ang_vel[:, k] * np.array([1, 1, 1, 0])[:, None], names)
    sc4 = type(sc)(names, tuple(sc.surfaces) + (sc.surfaces[0],), "rolling_twist")
    u0 = np.concatenate([tr["u"][0], tr["u"][0][:1]])
    P0 = np.diag([np.deg2rad(2.0) ** 2] * 6 + [1.0, 1.0])

    def start(info):
        return lambda *a, **kw: (u0, P0, {"how": "stub", **info})

    first = int(round(WindowOptions().min_samples * round(1 / (WindowOptions().fit_rate * np.median(np.diff(log.t)))))) - 1
    span = slice(first, first + 5)
    monkeypatch.setattr(window, "cold_start", start({"out_at_start": ["d"]}))
    res = estimate_window(log4, sc4)
    assert not res.in_contact[: first + 1, 3].any()
    err = np.linalg.norm(res.contact_point_tip[:, :3] - tr["contact_point_tip"], axis=-1) * 1e3
    monkeypatch.setattr(window, "cold_start", start({}))
    res_in = estimate_window(log4, sc4)
    err_in = np.linalg.norm(res_in.contact_point_tip[:, :3] - tr["contact_point_tip"], axis=-1) * 1e3
    assert err[span].max() < 0.3 and err_in[span].max() > 3 * err[span].max()


def test_probes_find_a_lower_minimum_and_none_at_the_truth(sphere_run):
    """The probes refit the window's data alone from each contact displaced: at the true contacts (noise-free
    rolling) they find no lower minimum (what they add there is the direction this segment leaves open: it
    turns the grasp about one axis); held by a tight prior 0.6 rad off on one finger, they find the true
    contacts as a lower minimum."""
    from kincontact.surfaces import tangent_basis
    from kincontact.window import _Fitter, _probe

    log, sc, tr = sphere_run
    d = _Data(log, sc)
    opt = WindowOptions()
    idx = np.arange(80, 141)
    n = sc.n
    D = 2 * n + 1
    s_true = tr["s"][80]
    kap = np.array([1 / 0.035])
    sigma2 = 1e-6 * float(np.mean(d.pb.z[idx] ** 2))
    fitter = _Fitter(d, opt, s_true, kap, np.eye(D) * 1e-4, sigma2)
    theta, J, _, _ = fitter.fit(np.zeros(D), idx)
    P_amb, better, fits, _ = _probe(fitter, theta, J, idx, opt)
    assert better is None and fits == n * 2 * len(opt.probe_angles)
    assert np.allclose(P_amb, P_amb.T) and np.linalg.eigvalsh(P_amb).min() > -1e-12
    E = tangent_basis(s_true)
    s_off = s_true.copy()
    s_off[1] = np.cos(0.6) * s_true[1] + np.sin(0.6) * E[1, :, 0]
    held = _Fitter(d, opt, s_off, kap, np.eye(D) * 1e8, sigma2)
    theta, J, _, _ = held.fit(np.zeros(D), idx)
    _, better, _, _ = _probe(held, theta, J, idx, opt)
    assert better is not None
    s_found = held.start(better)[0]
    # back from 34° to within a few degrees (the valley this segment leaves open)
    assert np.degrees(np.arccos(np.clip(np.sum(s_found * s_true, axis=-1), -1, 1))).max() < 5.0
    # residuals correlated over tau samples carry 1/tau of the information: a cost difference that would
    # decide between the minima for white residuals is within the tolerance, the data do not decide
    # (no switch; the difference is reported as ambiguity instead)
    weak = _Fitter(d, opt, s_off, kap, np.eye(D) * 1e-4, sigma2)  # the probes' data-only fits
    c_at = lambda th: float(np.sum(weak.fit(th, idx)[2].residual ** 2)) / sigma2  # noqa: E731
    c0, c1 = c_at(theta), c_at(better)
    white_tol = chi2.ppf(0.95, 2) * max(c0 / (idx.size * n * 6 - D), 1.0)
    assert c0 - c1 > white_tol
    tau = 2.0 * (c0 - c1) / white_tol
    P_tau, better_tau, _, alts = _probe(held, theta, J, idx, opt, tau=tau)
    assert better_tau is None and np.trace(P_tau[2:4, 2:4]) > 0.3**2 and alts
    # the next probe, 10 samples on, refits the carried minima from their contacts at its first sample (the
    # chart's inverse: the contacts of the start are those carried) and keeps the ambiguity they show
    idx2 = idx + 10
    s2 = held.trajectory(theta, idx).s[10]
    held2 = _Fitter(d, opt, s2, kap, np.eye(D) * 1e8, sigma2)
    for _, s_alt, k_alt in alts:
        th_alt = held2.coordinates(s_alt[10], k_alt)
        assert th_alt is not None
        np.testing.assert_allclose(held2.start(th_alt)[0], s_alt[10], atol=1e-12)
    theta2, J2, _, _ = held2.fit(np.zeros(D), idx2)
    P_kept, better2, fits2, alts2 = _probe(held2, theta2, J2, idx2, opt, tau=tau, carried=alts)
    assert better2 is None and np.trace(P_kept[2:4, 2:4]) > 0.3**2 and alts2
    assert fits2 == n * 2 * len(opt.probe_angles) + len(alts)
    assert held2.coordinates(-s2, k_alt) is None  # outside the chart
    # probes can be switched off; their angles must be positive
    assert WindowOptions(probe_every=0.0).probe_every == 0.0
    with pytest.raises(InputError, match="probe_angles"):
        WindowOptions(probe_angles=(0.6, -1.0))


def test_fit_without_the_final_jacobian_and_the_normal_equations(sphere_run):
    """A fit that needs only θ and the residual (the probes') rolls the last trial out without sensitivities and
    ends at the same θ with the same residual; the normal equations the solver gets are those of the residual
    and Jacobian that the fit returns (``JᵀJ``, ``Jᵀr``, ``½ |r|²``)."""
    from kincontact.window import _Fitter

    log, sc, tr = sphere_run
    d = _Data(log, sc)
    opt = WindowOptions()
    idx = np.arange(80, 141)
    n = sc.n
    D = 2 * n + 1
    s_ref = tr["s"][80] + 0.03  # off the truth: the fit takes all its iterations
    s_ref /= np.linalg.norm(s_ref, axis=-1, keepdims=True)
    fitter = _Fitter(d, opt, s_ref, np.array([20.0]), np.eye(D) * 1e-4, 1e-6 * float(np.mean(d.pb.z[idx] ** 2)))
    theta, J, ro, lm = fitter.fit(np.zeros(D), idx)
    theta2, J2, ro2, lm2 = fitter.fit(np.zeros(D), idx, jacobian=False)
    assert lm.iterations == opt.max_iter and lm.status is Status.MAX_ITER
    np.testing.assert_array_equal(theta2, theta)
    np.testing.assert_array_equal(ro2.residual, ro.residual)
    assert lm2.cost == lm.cost and (J2 is None) == lm.log[-1].accepted
    r, J1 = fitter.residual_jacobian(theta, ro)
    np.testing.assert_array_equal(J1, J)
    f, g, H = fitter.normal(theta, ro)
    assert f == pytest.approx(0.5 * r @ r, rel=1e-12)
    np.testing.assert_allclose(g, J.T @ r, rtol=1e-10, atol=1e-10 * np.abs(J.T @ r).max())
    np.testing.assert_allclose(H, J.T @ J, rtol=1e-10, atol=1e-12 * np.abs(H).max())


def test_a_finger_out_of_contact_is_refitted_back_in_where_it_touches_and_not_where_it_does_not(sphere_run):
    """Out of contact, a finger is tested at the contact it had: a wrong one would keep it out for good. The
    re-acquisition refits it as touching over the window's last ``reacquire_every`` s: a touching finger whose
    estimate is 0.5 rad off comes back, its contact moved toward the truth; a tip held still beside the thumb
    does not."""
    from kincontact.logs import FingertipLog
    from kincontact.scene import Scene
    from kincontact.surfaces import tangent_basis
    from kincontact.window import _Fitter, _reacquire

    log, sc, tr = sphere_run
    p4 = log.tip_pos[:, :1] + np.array([0.0, 0.03, 0.0])
    z = np.zeros_like(p4)
    big = FingertipLog(log.t, np.concatenate([log.tip_pos, p4], axis=1), np.concatenate([log.tip_rot, log.tip_rot[:, :1]], axis=1),
                       np.concatenate([log.tip_lin_vel, z], axis=1), np.concatenate([log.tip_ang_vel, z], axis=1),
                       tuple(log.finger_names) + ("idle",))
    sc4 = Scene(tuple(sc.finger_names) + ("idle",), tuple(sc.surfaces) + (sc.surfaces[0],), "rolling_twist")
    d = _Data(big, sc4)
    opt = WindowOptions(presence_ratio=5.0, reacquire_every=0.2)
    idx = np.arange(80, 141)
    D = 9
    n_free = np.array([ct.n_free for ct in sc4.contact_types])
    s_true = np.concatenate([tr["s"][80], tr["s"][80][:1]])
    E = tangent_basis(s_true)
    s_ref = s_true.copy()
    s_ref[1] = np.cos(0.5) * s_true[1] + np.sin(0.5) * E[1, :, 0]  # finger 1's estimate 29° off
    kap = np.array([1 / 0.035])
    sigma2 = 1e-6 * float(np.mean(d.pb.z[idx, :3] ** 2))
    Lam = np.eye(D) * 1e2
    for out, touches in ((1, True), (3, False)):
        d.mask[:] = 1.0
        d.mask[:, [1, 3]] = 0.0  # both out of contact as far as the fit knows
        if out == 3:
            d.mask[:, 1] = 1.0
        ref = s_true if out == 3 else s_ref
        fitter = _Fitter(d, opt, ref, kap, Lam, sigma2)
        theta, _, ro, _ = fitter.fit(np.zeros(D), idx)
        found = _reacquire(fitter, theta, ro.residual, idx, out, opt, n_free)
        assert (found is not None) == touches
        if touches:
            trial, th = found[0], found[1]
            s_found = trial.start(th)[0][out]
            # one refit of the window's few last samples: most of the way back (the fits that follow refine it)
            assert np.degrees(np.arccos(np.clip(s_found @ s_true[out], -1, 1))) < 0.6 * np.degrees(0.5)
        else:  # and the data's mask is as it was
            assert not d.mask[idx, 3].any()


def test_fit_scale_counts_the_residual_degrees_of_freedom():
    from kincontact.window import _fit_scale

    rng = np.random.default_rng(3)
    n_free = np.array([3, 3, 3, 2])  # three rolling contacts and one point contact
    mask = np.ones((400, 4))
    mask[:100, 3] = 0.0  # finger 3 out for the first 100 samples
    dof = 100 * (9 - 6) + 300 * (13 - 6) - 7
    # residuals of exactly the noise model's size: cost = dof σ² gives 1, twice the variance gives 2
    sigma2 = 0.3
    e = rng.normal(size=(400, 4, 6))
    e *= np.sqrt(dof * sigma2 / np.sum(e * e))
    assert _fit_scale(e, mask, n_free, 7, sigma2) == pytest.approx(1.0)
    assert _fit_scale(np.sqrt(2.0) * e, mask, n_free, 7, sigma2) == pytest.approx(2.0)
    assert _fit_scale(0.5 * e, mask, n_free, 7, sigma2) == 1.0  # never below 1
    assert _fit_scale(e[:2], mask[:2], n_free, 7, sigma2) == 1.0  # no degrees of freedom left: no factor


@pytest.fixture(scope="module")
def noisy_run():
    sim = paper_scenario(noise=3e-4, t_end=6.0, progress=False)  # its joint noise model gives the twist covariance
    return sim.fingertip_log, sim.scene(), sim.truth


def test_residuals_above_the_noise_model_widen_the_covariance_and_a_good_fit_is_not_widened(noisy_run):
    """A misfit the fit's residuals show (here: a noise model whose variance is 100 times too small, as a model
    error looks to the fit) scales the reported covariance by the cost per degree of freedom, so that it covers the
    truth again; with the true noise model the factor is 1 and nothing changes. The points never change."""
    from kincontact._linalg import tangent_mahalanobis2

    log, sc, tr = noisy_run
    under = FingertipLog(log.t, log.tip_pos, log.tip_rot, log.tip_lin_vel, log.tip_ang_vel, log.finger_names, log.twist_cov / 100)
    late = log.t >= 2.0

    def run(lg, on):
        # the undetermined marking (kincontact.convexity) off too: it widens the contacts the data leave wide
        r = estimate_window(lg, sc, u0=tr["u"][0], options=WindowOptions(fit_scale=on, hindsight=False, convexity=None, max_point_std=None))
        e = r.contact_point_tip - tr["contact_point_tip"]
        covered = np.mean(tangent_mahalanobis2(r.point_cov_tip, e)[late] <= chi2.ppf(0.95, 2))
        return r, covered

    good_on, cov_on = run(log, True)
    good_off, cov_off = run(log, False)
    k = good_on.init["fit_scale"]
    assert np.all(good_off.init["fit_scale"] == 1.0) and np.all(k >= 1.0)
    assert np.mean(k[late] == 1.0) > 0.9  # the true noise model explains the residuals
    np.testing.assert_array_equal(good_on.contact_point_tip, good_off.contact_point_tip)
    np.testing.assert_array_equal(good_on.point_cov_tip[k == 1.0], good_off.point_cov_tip[k == 1.0])
    assert abs(cov_on - cov_off) <= 0.01 and cov_off > 0.85

    bad_on, cov_bad_on = run(under, True)
    bad_off, cov_bad_off = run(under, False)
    np.testing.assert_array_equal(bad_on.contact_point_tip, bad_off.contact_point_tip)
    # the residuals carry the missing factor of 100 (less the fitted parameters' share and the robust weights)
    assert 50 < np.median(bad_on.init["fit_scale"][late]) < 120
    assert cov_bad_off < 0.7 and cov_bad_on > 0.9  # measured 0.63 (0.51 before the presence defaults changed) and 0.98


def _constructed_views(m: int, sd: float):
    """Two fingers on fixed rays over ``m`` samples (0.01 s apart), each reported with the covariance ``sd² I``
    and in contact, a later view every 5 samples (0.05 s: a 1 s span holds 20). Returns ``(t, S, cov, inc, j,
    late)``, ``late(e)`` the views' rays offset by the tangent coordinates ``e (k, 2, 2)``."""
    from kincontact.surfaces import tangent_basis

    n = 2
    t = np.arange(m) * 0.01
    S = np.broadcast_to(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), (m, n, 3)).copy()
    cov = np.broadcast_to(np.eye(2) * sd**2, (m, n, 2, 2)).copy()
    j = np.arange(0, m, 5)
    E = tangent_basis(S[j])

    def late(e):
        s = S[j] + np.einsum("kfia,kfa->kfi", E, e)
        return s / np.linalg.norm(s, axis=-1, keepdims=True)

    return t, S, cov, np.ones((m, n), dtype=bool), j, late


def test_hindsight_widens_the_covariance_where_later_views_fall_outside_it():
    """The calibration of ``WindowOptions.hindsight`` on constructed views: offsets of the size the covariance
    claims leave it (a factor near 1), offsets ten times larger scale it by about a hundred, a single far offset
    is added to the covariance until the next view and flagged, and samples out of contact count for nothing."""
    from kincontact.window import _hindsight

    rng = np.random.default_rng(5)
    m, n, sd = 400, 2, 0.01
    t, S, cov, inc, j, late = _constructed_views(m, sd)
    inc[200:, 1] = False
    size = np.where(j < 200, sd, 10 * sd)[:, None]
    e = rng.normal(size=(j.size, n, 2)) * size[..., None]
    e[:, 1] = rng.normal(size=(j.size, 2)) * sd
    e[10, 1] = [20 * sd, 0.0]  # one far view of finger 1 at sample 50
    e[60:, 1] = 50 * sd  # far views while finger 1 is out of contact: ignored
    h = _hindsight(t, j, late(e), S, cov, inc, 1.0)
    k = h["scale"]
    assert np.all(k >= 1.0)
    assert np.median(k[:150, 0]) < 1.6 and 50 < np.median(k[260:, 0]) < 200
    assert np.all(k[200:, 1] < 1.6)
    assert h["disagree"][50:55, 1].all() and not h["disagree"][55:200, 1].any() and not h["disagree"][200:, 1].any()
    a = 20 * sd  # the offset's tangent coordinate; on the unit ray that is sin(atan(a))
    np.testing.assert_allclose(np.trace(h["added"][50, 1]), a**2 / (1 + a**2), rtol=1e-9)
    assert np.all(h["added"][55:, 1] == 0.0)


def test_hindsight_widens_the_viewing_fits_own_reports_too():
    """Two confident answers that contradict each other: the later fit's view of a sample and what was reported
    there. Which one is right the data do not say, so the samples the viewing fit reports itself (``own``) are
    widened alike: the scale of the views ten times too large reaches the samples their fits reported (and
    not the others), and a single far view's offset is added there too."""
    from kincontact.window import _hindsight

    rng = np.random.default_rng(5)
    m, n, sd = 400, 2, 0.01
    t, S, cov, inc, j, late = _constructed_views(m, sd)
    own = np.stack([j + 100, j + 104], axis=1).clip(0, m - 1)  # each fit reports the samples a window after its view
    e = rng.normal(size=(j.size, n, 2)) * sd
    e[20:40, 0] *= 10  # finger 0: the views of samples 100-199 ten times the claimed size
    e[10, 1] = [20 * sd, 0.0]  # finger 1: one far view of sample 50, by the fit that reports samples 150-154
    s_late = late(e)
    alone, both = (_hindsight(t, j, s_late, S, cov, inc, 1.0, o) for o in (None, own))
    k0, k1 = alone["scale"][:, 0], both["scale"][:, 0]
    assert np.median(k0[100:200]) > 20 and np.median(k1[100:200]) == np.median(k0[100:200])
    assert np.median(k0[210:300]) < 2 and np.median(k1[210:300]) > 20  # the views' own fits' samples
    assert np.median(k1[:100]) < 1.6 and np.median(k1[320:]) < 2  # nobody else's
    assert both["disagree"][150:155, 1].all() and not alone["disagree"][150:155, 1].any()
    np.testing.assert_allclose(np.trace(both["added"][152, 1]), np.trace(both["added"][50, 1]), rtol=1e-9)
    assert np.trace(both["added"][50, 1]) > 0 and np.all(both["added"][155:200, 1] == 0.0)


def test_later_fits_that_disagree_widen_the_covariance_that_missed_them():
    """A cold start under 1e-3 rad of noise converges over seconds; the later fits' view of the samples it
    reported meanwhile widens their covariance until it covers the truth about as often as it claims. The points
    stay the same."""
    from kincontact._linalg import tangent_mahalanobis2

    sim = paper_scenario(noise=1e-3, t_end=6.0, progress=False)
    log, sc, tr = sim.fingertip_log, sim.scene(), sim.truth
    opts = [WindowOptions(hindsight=on, convexity=None, max_point_std=None) for on in (False, True)]  # hindsight alone
    runs = [estimate_window(log, sc, options=o) for o in opts]
    d2 = [tangent_mahalanobis2(r.point_cov_tip, r.contact_point_tip - tr["contact_point_tip"]) for r in runs]
    off, on = (np.mean(d <= chi2.ppf(0.95, 2)) for d in d2)
    np.testing.assert_array_equal(runs[0].contact_point_tip, runs[1].contact_point_tip)
    assert np.all(runs[0].init["hindsight_scale"] == 1.0) and np.all(runs[1].init["hindsight_scale"] >= 1.0)
    assert off < 0.85 and on > 0.9  # measured 0.81 and 0.94
