"""The two-way cross-check: the reversed log is the same motion played backwards, a reversed result is put
back in order, the disagreement of two runs calibrates covariances that are too small (coverage of the
truth back near its nominal level) and widens the covariance to cover the other run where they disagree."""

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from kincontact.crosscheck import CrossCheckOptions, cross_check, reversed_log, reversed_result
from kincontact.errors import InputError
from kincontact.observer import observe
from kincontact.scene import Scene
from kincontact.surfaces import Sphere
from kincontact.synthetic import synthetic_log

R_TIP = 0.012


@pytest.fixture(scope="module")
def run():
    sc = Scene.uniform([Sphere(R_TIP)] * 3, "rolling_twist")
    log, tr = synthetic_log(sc, m=120, rng=3)
    res = observe(log, sc, u0=tr["u"])
    return sc, log, tr, res


def test_reversed_log_is_the_motion_backwards_and_reverses_back(run):
    _, log, _, _ = run
    rl = reversed_log(log)
    np.testing.assert_allclose(np.diff(rl.t), np.diff(log.t)[::-1])
    np.testing.assert_allclose(rl.tip_pos[0], log.tip_pos[-1])
    np.testing.assert_allclose(rl.twists[3], -log.twists[-4])
    back = reversed_log(rl)
    for name in ("t", "tip_pos", "tip_rot", "tip_lin_vel", "tip_ang_vel"):
        np.testing.assert_allclose(getattr(back, name), getattr(log, name), atol=1e-15)


def test_reversed_result_restores_order_and_negates_velocities(run):
    _, log, _, res = run
    rr = reversed_result(res, log.t[0] + log.t[-1] - log.t[::-1])
    np.testing.assert_allclose(rr.contact_point_tip[0], res.contact_point_tip[-1])
    np.testing.assert_allclose(rr.object_ang_vel[5], -res.object_ang_vel[-6])
    back = reversed_result(rr, log.t)
    np.testing.assert_allclose(back.point_cov_tip, res.point_cov_tip)
    np.testing.assert_allclose(back.t, log.t)


def _tangent_noise(rng, p, std):
    """Gaussian offsets of std ``std`` (m) per tangent axis at the sphere points ``p (m, n, 3)``."""
    nrm = p / np.linalg.norm(p, axis=-1, keepdims=True)
    e = rng.normal(scale=std, size=p.shape)
    return e - np.sum(e * nrm, -1, keepdims=True) * nrm


def _tangent_cov(p, std):
    nrm = p / np.linalg.norm(p, axis=-1, keepdims=True)
    return std**2 * (np.eye(3) - nrm[..., :, None] * nrm[..., None, :])


def _coverage(p, C, truth):
    d = p - truth
    w, V = np.linalg.eigh(C)
    proj = np.einsum("...ik,...i->...k", V[..., 1:], d)
    d2 = np.sum(proj**2 / w[..., 1:], axis=-1)
    return float(np.mean(d2 <= chi2.ppf(0.95, 2)))


def test_two_runs_calibrate_a_covariance_three_times_too_small(run):
    sc, _, tr, res = run
    rng = np.random.default_rng(0)
    truth = res.contact_point_tip.copy()
    true_std, reported = 1e-3, 0.33e-3
    small = _tangent_cov(truth, reported)
    fwd, bwd = (dataclasses.replace(res, contact_point_tip=truth + _tangent_noise(rng, truth, true_std), point_cov_tip=small)
                for _ in range(2))
    assert _coverage(fwd.contact_point_tip, fwd.point_cov_tip, truth) < 0.35
    out = cross_check(fwd, bwd, sc, CrossCheckOptions(calibration_span=0.3))
    cov = _coverage(out.contact_point_tip, out.point_cov_tip, truth)
    assert 0.85 <= cov <= 0.995
    scale = out.init["cross_check"]["scale"]
    assert 5.0 < np.median(scale) < 15.0  # (1 / 0.33)² ≈ 9
    # honest covariances are left alone: the factor never goes below one and stays near it
    fwd2 = dataclasses.replace(fwd, point_cov_tip=_tangent_cov(truth, true_std))
    bwd2 = dataclasses.replace(bwd, point_cov_tip=_tangent_cov(truth, true_std))
    out2 = cross_check(fwd2, bwd2, sc)
    s2 = out2.init["cross_check"]["scale"]
    assert s2.min() >= 1.0 and np.median(s2) < 1.6
    np.testing.assert_array_equal(out2.contact_point_tip, fwd2.contact_point_tip)  # the point stays the forward run's


def test_disagreeing_runs_widen_the_covariance_to_cover_the_other_answer(run):
    sc, _, _, res = run
    p = res.contact_point_tip
    off = np.zeros_like(p)
    off[60:, 1] = _tangent_noise(np.random.default_rng(1), p[60:, 1], 1.0)
    off[60:, 1] *= 5e-3 / np.linalg.norm(off[60:, 1], axis=-1, keepdims=True)  # 5 mm along the surface
    small = _tangent_cov(p, 0.2e-3)
    fwd = dataclasses.replace(res, point_cov_tip=small)
    bwd = dataclasses.replace(res, contact_point_tip=p + off, point_cov_tip=small)
    out = cross_check(fwd, bwd, sc)
    # the other run's answer lies inside the reported 95 % region, also where the calibration absorbed it
    assert _coverage(out.contact_point_tip[62:, 1], out.point_cov_tip[62:, 1], (p + off)[62:, 1]) == 1.0
    assert _coverage(fwd.contact_point_tip[62:, 1], fwd.point_cov_tip[62:, 1], (p + off)[62:, 1]) == 0.0
    # the other fingers keep their covariance
    np.testing.assert_allclose(out.point_cov_tip[:, 0], small[:, 0])


def test_results_of_other_runs_and_bad_options_are_refused(run):
    sc, _, _, res = run
    short = dataclasses.replace(res, t=res.t[:-1])
    with pytest.raises(InputError):
        cross_check(res, short, sc)
    with pytest.raises(InputError):
        CrossCheckOptions(level=1.5)
    with pytest.raises(InputError):
        CrossCheckOptions(calibration_span=-1.0)


def test_fresh_noise_on_the_reversed_log_follows_the_twist_covariance(run):
    sc, log, _, _ = run
    rng = np.random.default_rng(5)
    A = rng.standard_normal((6, 4)) * np.r_[1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2][:, None]
    cov = np.broadcast_to(A @ A.T, (log.m, log.n, 6, 6))  # rank 4, like a four-joint finger
    noisy = dataclasses.replace(log, twist_cov=cov)
    z = reversed_log(noisy, np.random.default_rng(0)).twists - reversed_log(noisy).twists
    Cp = np.linalg.pinv(A @ A.T, hermitian=True, rcond=1e-9)
    nis = np.einsum("mfi,ij,mfj->mf", z, Cp, z)
    assert abs(nis.mean() - 4.0) < 0.5  # χ²(4) on average
    null = np.linalg.svd(A.T)[2][-2:]  # directions the covariance says are noise-free stay so
    assert np.abs(z @ null.T).max() < 1e-12


def test_the_backward_pass_in_a_second_process_gives_the_same_numbers(run, monkeypatch):
    """estimate_fingertip_log runs the backward pass in a forked process beside the forward one
    (PipelineOptions.parallel): every array of the result equals the one of the sequential run. With other
    threads running it stays in one process (a fork would copy their held locks)."""
    import multiprocessing as mp

    from kincontact.pipeline import estimate_fingertip_log

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork on this platform: the backward pass runs in this process")
    import threading

    import kincontact.pipeline as pipeline

    sc, log, tr, _ = run
    one = estimate_fingertip_log(log, sc, "observer", u0=tr["u"], parallel=False)
    # the test runner's own threads would make the pipeline stay in one process: the fork path is what is tested
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    assert pipeline._second_process() is not None
    two = estimate_fingertip_log(log, sc, "observer", u0=tr["u"], parallel=True)
    for f in dataclasses.fields(one):
        a, b = getattr(one, f.name), getattr(two, f.name)
        if isinstance(a, np.ndarray) and f.name != "cycle_time":
            np.testing.assert_array_equal(a, b, err_msg=f.name)
    np.testing.assert_array_equal(one.init["cross_check"]["scale"], two.init["cross_check"]["scale"])


def test_no_second_process_while_other_threads_run():
    import threading

    import kincontact.pipeline as pipeline

    stop = threading.Event()
    th = threading.Thread(target=stop.wait)
    th.start()
    try:
        assert pipeline._second_process() is None
    finally:
        stop.set()
        th.join()
