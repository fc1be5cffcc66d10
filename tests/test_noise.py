"""Noise estimated from a joint log: high-frequency content, velocities differenced from the angles,
measured velocities, hints; and the pipeline that carries it into the fingertip log's covariance."""

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.noise import Q_STD_FLOOR, estimate_joint_noise, hf_noise_std


def _smooth(t, nq=4):
    f = np.array([0.7, 1.1, 1.9, 2.6])[:nq]
    return 0.4 * np.sin(2 * np.pi * f[None] * t[:, None] + np.arange(nq)[None]) + 0.1 * np.sin(2 * np.pi * 0.3 * t)[:, None]


@pytest.mark.parametrize("rate", [200.0, 1000.0])
@pytest.mark.parametrize("sigma", [1e-4, 1e-3])
def test_white_noise_on_a_smooth_signal_is_recovered(rate, sigma):
    t = np.arange(0, 6, 1 / rate)
    x = _smooth(t) + sigma * np.random.default_rng(1).standard_normal((t.size, 4))
    est = hf_noise_std(x)
    np.testing.assert_allclose(est, sigma, rtol=0.12)


def test_a_smooth_signal_alone_leaks_in_only_as_its_fourth_difference():
    """A sinusoid's k-th difference is (ω Δt)^k times its amplitude: what the estimate can see of it."""
    dt = 1 / 200
    t = np.arange(0, 6, dt)
    w = 2 * np.pi * np.array([0.7, 1.1, 1.9, 2.6])
    bound = (0.4 * (w * dt) ** 4 + 0.1 * (2 * np.pi * 0.3 * dt) ** 4) / np.sqrt(70)
    est = hf_noise_std(_smooth(t))
    # (the robust scale of a sinusoid of amplitude a is 1.48 a sin(π/4) = 1.05 a)
    assert np.all(est < 1.1 * bound) and np.all(est > 0.9 * bound)


def test_velocities_differenced_from_the_angles():
    rate, sigma = 200.0, 1e-3
    t = np.arange(0, 6, 1 / rate)
    q = _smooth(t) + sigma * np.random.default_rng(2).standard_normal((t.size, 4))
    qd = np.gradient(q, t, axis=0)
    expect = sigma * rate / np.sqrt(2)
    # the tool differenced them itself ...
    a = estimate_joint_noise(t, q, qd, derived=True)
    # ... or the log carries central differences of its own angles: recognised as such
    b = estimate_joint_noise(t, q, qd, derived=False)
    for n in (a, b):
        assert n.qd_source == "derived"
        np.testing.assert_allclose(n.qd_std, expect, rtol=0.12)
        np.testing.assert_allclose(n.q_std, sigma, rtol=0.12)
    # and the empirical noise of those velocities is what was estimated
    emp = np.std(qd - np.gradient(_smooth(t), t, axis=0), axis=0)
    np.testing.assert_allclose(b.qd_std, emp, rtol=0.15)


def test_measured_velocities_get_their_own_estimate_and_hints_win():
    rate = 200.0
    t = np.arange(0, 6, 1 / rate)
    rng = np.random.default_rng(3)
    q = _smooth(t) + 2e-4 * rng.standard_normal((t.size, 4))
    qd = np.gradient(_smooth(t), t, axis=0) + 0.02 * rng.standard_normal((t.size, 4))
    n = estimate_joint_noise(t, q, qd, derived=False)
    assert n.qd_source == "estimated"
    np.testing.assert_allclose(n.qd_std, 0.02, rtol=0.12)
    h = estimate_joint_noise(t, q, qd, derived=False, joint_noise=1e-3, velocity_noise=0.05)
    assert (h.q_source, h.qd_source) == ("given", "given")
    np.testing.assert_array_equal(h.q_std, 1e-3)
    np.testing.assert_array_equal(h.qd_std, 0.05)


def test_noise_free_logs_are_floored_and_bad_shapes_refused():
    t = np.arange(0, 2, 0.005)
    q = _smooth(t)
    n = estimate_joint_noise(t, q, np.gradient(q, t, axis=0), derived=True)
    assert np.all(n.q_std == Q_STD_FLOOR) and np.all(n.qd_std > 0)
    with pytest.raises(InputError):
        estimate_joint_noise(t, q, q[:, :2], derived=False)


def test_pipeline_gives_the_fingertip_log_the_estimated_covariance():
    """The covariance the pipeline attaches equals the one built from the same noise given as a hint."""
    from kincontact.hands.models import load_hand
    from kincontact.pipeline import PipelineOptions, joint_fingertip_log
    from kincontact.sim.simulate import paper_scenario

    sim = paper_scenario(noise=1e-3, t_end=2.0, progress=False)
    jl = sim.joint_log
    hand = load_hand("dlr_hand_ii")
    flog, noise = joint_fingertip_log(hand, jl)
    assert noise.q_source == "estimated"
    flog2, _ = joint_fingertip_log(hand, jl, PipelineOptions(joint_noise=float(np.median(noise.q_std)), velocity_noise=None))
    assert flog.twist_cov is not None and flog2.twist_cov is not None
    ratio = np.trace(flog.twist_cov, axis1=-2, axis2=-1) / np.trace(flog2.twist_cov, axis1=-2, axis2=-1)
    assert 0.5 < np.median(ratio) < 2.0
