"""The online observer: convergence on sphere and box, streaming = batch, lost contacts flagged, bad input."""

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.logs import FingertipLog
from kincontact.observer import Observer, ObserverOptions, observe
from kincontact.simulate import box_scenario, paper_scenario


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
