"""Live tracking from joint samples: the batch call's numbers, derived velocities one sample behind, online noise."""

import numpy as np
import pytest

import kincontact as kc
from kincontact.errors import InputError
from kincontact.logs import JointLog
from kincontact.observer import observe
from kincontact.pipeline import joint_fingertip_log
from kincontact.scene import Scene
from kincontact.sim.simulate import paper_scenario
from kincontact.tracker import Tracker, TrackerOptions

_FIELDS = ("contact_point_tip", "contact_point_world", "point_cov_tip", "object_ang_vel", "curvature", "chi2")


@pytest.fixture(scope="module")
def paper():
    sim = paper_scenario(t_end=1.5, progress=False)
    return sim.hand, sim.joint_log, sim.truth["u"][0]


def _same(res, ref, rtol=1e-8):
    assert np.allclose(res.t, ref.t, rtol=0, atol=0)
    for k in _FIELDS:
        x, y = getattr(res, k), getattr(ref, k)
        np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol * np.abs(y).max(), err_msg=k)
    for k in ("consistent", "in_contact"):
        assert np.array_equal(getattr(res, k), getattr(ref, k)), k


# observe() then marks undetermined contacts over its result (kincontact.convexity), which the tracker's
# control-loop estimates leave out: compared without it
_UNMARKED = kc.ObserverOptions(convexity=None, max_point_std=None)


def _batch(hand, log, u0):
    """The batch path on the same joint log: its fingertip log (noise estimated from the whole log) observed
    (estimate_joint_log's observer run, before any cross-check of the pipeline), and the noise model."""
    flog, noise = joint_fingertip_log(hand, log)
    scene = Scene(tuple(hand.finger_names), tuple(hand.surfaces), "rolling_twist")  # pyright: ignore[reportArgumentType]  # one type for all
    return observe(flog, scene, u0=u0, options=_UNMARKED), noise


def _track(hand, log, u0, noise, derived, options=None):
    tr = kc.Tracker(hand, options=options, u0=u0, noise=noise)
    first = None
    for j in range(log.m):
        est = tr.update(log.t[j], log.q[j], None if derived else log.qd[j])
        if first is None and est is not None:
            first = (j, est.t)
    tr.finish()
    return tr, first


def test_tracker_gives_the_batch_numbers_with_measured_velocities(paper):
    hand, log, u0 = paper
    ref, noise = _batch(hand, log, u0)
    tr, first = _track(hand, log, u0, noise, derived=False)
    assert first == (0, log.t[0])  # no delay with measured velocities
    _same(tr.result(), ref)


def test_tracker_gives_the_batch_numbers_with_derived_velocities_one_sample_behind(paper):
    hand, log, u0 = paper
    log = JointLog(log.t, log.joint_names, log.q)  # no velocities: derived from the angles
    ref, noise = _batch(hand, log, u0)
    tr, first = _track(hand, log, u0, noise, derived=True)
    assert first == (2, log.t[1])  # the estimate at t_1 needs t_2
    res = tr.result()
    assert len(res.t) == log.m  # finish() gave the last sample
    _same(res, ref)


def test_online_noise_estimate_follows_the_batch_estimate(paper):
    hand, log, u0 = paper
    ref, batch = _batch(hand, log, u0)
    tr, first = _track(hand, log, u0, None, derived=False, options=TrackerOptions(warmup=40, noise_every=20, noise_window=200))
    assert first is not None and first[0] == 39  # the warm-up samples are buffered, then all processed
    res = tr.result()
    assert len(res.t) == log.m
    assert tr.noise is not None
    # the robust estimate over a 200-sample window is the batch estimate over the whole log to within its spread
    r = np.median(tr.noise.q_std) / np.median(batch.q_std)
    assert 0.7 < r < 1.4, r
    # and the contacts tracked with it are the batch's to well within their uncertainty
    err = np.linalg.norm(res.contact_point_tip - ref.contact_point_tip, axis=-1)
    std = np.sqrt(np.trace(ref.point_cov_tip, axis1=-2, axis2=-1))
    assert np.median(err / std) < 0.5
    assert np.array_equal(res.in_contact[-20:], ref.in_contact[-20:])


def test_online_noise_estimate_is_renewed_every_noise_every_samples(paper):
    """Without a given noise model the estimate is redone every ``noise_every`` samples over the last
    ``noise_window``: when the joint noise grows tenfold after the warm-up, the estimate follows."""
    hand, log, u0 = paper
    rng = np.random.default_rng(3)
    step = np.where(np.arange(log.m) < 30, 1e-4, 1e-3)[:, None]
    q = log.q + step * rng.standard_normal(log.q.shape)
    noisy = JointLog(log.t, log.joint_names, q, None)
    tr = kc.Tracker(hand, options=TrackerOptions(warmup=20, noise_every=5, noise_window=20), u0=u0)
    first = None
    for j in range(noisy.m):
        tr.update(noisy.t[j], noisy.q[j])
        if first is None and tr.noise is not None:
            first = np.median(tr.noise.q_std)
    assert first is not None and tr.noise is not None
    assert np.median(tr.noise.q_std) > 5 * first


def test_tracker_on_the_allegro_gives_the_batch_fingertip_log():
    """Pinocchio's Allegro: the tracker's per-sample poses, twists and covariances are the batch fingertip log's
    rows (the estimates' equality is shown on the chain hand above: on random joint motions the contacts are
    not determined, and round-off of the twists, 2e-16, is amplified without bound)."""
    pytest.importorskip("pinocchio")
    try:
        hand = kc.load_hand("allegro_right")
    except kc.KinContactError as exc:  # example-robot-data not installed
        pytest.skip(str(exc))
    m, nq = 20, hand.nq
    t = np.arange(m) * 0.005
    rng = np.random.default_rng(0)
    q = 0.4 + 0.2 * np.sin(2 * np.pi * 1.5 * t[:, None] + rng.uniform(0, 6, nq)) + 1e-4 * rng.normal(size=(m, nq))
    log = JointLog(t, hand.joint_names, q, np.gradient(q, t, axis=0))
    flog, noise = joint_fingertip_log(hand, log)
    tr = Tracker(hand, u0=np.tile(np.deg2rad([0.0, 60.0]), (hand.n, 1)), noise=noise)
    for j in range(m):
        R, p, V, C = tr.fingertips(q[j], log.qd[j], noise)  # pyright: ignore[reportOptionalSubscript]
        # the tracker's kinematics are compiled (kincontact.hands.compiled): equal to Pinocchio's to round-off
        np.testing.assert_allclose(R, flog.tip_rot[j], rtol=0, atol=1e-14)
        np.testing.assert_allclose(p, flog.tip_pos[j], rtol=0, atol=1e-14 * np.abs(p).max())
        np.testing.assert_allclose(V, flog.twists[j], rtol=1e-12, atol=1e-13 * np.abs(V).max())
        np.testing.assert_allclose(C, flog.twist_cov[j], rtol=1e-10, atol=1e-12 * np.abs(C).max())  # pyright: ignore[reportOptionalSubscript]
        est = tr.update(t[j], q[j], log.qd[j])  # pyright: ignore[reportOptionalSubscript]
        assert est is not None and np.all(np.isfinite(est.contact_point_tip)) and est.in_contact is not None


def test_bad_samples_are_refused(paper):
    hand, log, u0 = paper
    tr = Tracker(hand, u0=u0, noise=joint_fingertip_log(hand, log)[1])
    tr.update(0.0, log.q[0], log.qd[0])
    with pytest.raises(InputError, match="time must increase"):
        tr.update(0.0, log.q[1], log.qd[1])
    with pytest.raises(InputError, match="q"):
        tr.update(1.0, log.q[1][:-1], log.qd[1])
    with pytest.raises(InputError, match="qd with every sample"):
        tr.update(1.0, log.q[1])
    with pytest.raises(InputError, match="warmup"):
        TrackerOptions(warmup=5)
    with pytest.raises(InputError):
        Tracker(hand, fingers=["no such finger"], u0=u0)


def test_tracker_cold_start_over_the_warm_up_is_the_batch_cold_start(paper):
    """Without u0 the tracker identifies the start over its buffered warm-up; over the window the batch start
    used (it lengthens its window while a contact is undetermined, a stream cannot look ahead) it is the same."""
    hand, log, _ = paper
    flog, noise = joint_fingertip_log(hand, log)
    scene = Scene(tuple(hand.finger_names), tuple(hand.surfaces), "rolling_twist")  # pyright: ignore[reportArgumentType]  # one type for all
    ref = observe(flog, scene, options=_UNMARKED)  # batch identification over the first init_window samples, or more
    k = int(ref.init.window)  # pyright: ignore[reportArgumentType]
    opt = TrackerOptions(warmup=k, observer=kc.ObserverOptions(init_window=k))
    tr, first = _track(hand, log, None, noise, derived=False, options=opt)
    assert first is not None and first == (k - 1, log.t[k - 1])  # buffered, then all processed (the newest returned)
    res = tr.result()
    assert "batch identification" in res.init.how and res.init.window == k
    # the start is a multi-start iterative fit of twists that differ from the batch's at 1e-16 (summation
    # order): it and what follows agree to 1e-6 instead of 1e-8
    _same(res, ref, rtol=1e-6)
