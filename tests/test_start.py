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
