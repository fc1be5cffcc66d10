"""The Levenberg–Marquardt solver (kincontact.solver): convergence, statuses, the never-worse rule, both forms."""

from __future__ import annotations

import numpy as np
import pytest

from kincontact.errors import InputError
from kincontact.solver import LMOptions, Prior, Status, minimize


def rosenbrock(x):
    r = np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])
    J = np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])
    return r, J


def as_normal(fun):
    def normal(x):
        r, J = fun(x)
        return 0.5 * r @ r, J.T @ r, J.T @ J

    return normal


def test_rosenbrock_converges_to_the_minimum():
    res = minimize(rosenbrock, [-1.2, 1.0], options=LMOptions(max_iter=200))
    assert res.status.converged, res.status
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-8)
    assert res.cost < 1e-20
    assert res.iterations == len(res.log) and res.evaluations == res.iterations + 1


def test_never_accepts_a_worse_step():
    # bold first steps (little damping) on Rosenbrock: trials that increase the cost are tried and rejected;
    # the current point's cost never increases, and a trial is accepted only if its cost is not above it
    rejected = 0
    for x0 in ([-1.2, 1.0], [3.0, -2.0], [-4.0, 9.0]):
        trials = []

        def fun(x):
            r, J = rosenbrock(x)
            trials.append(0.5 * r @ r)
            return r, J

        res = minimize(fun, x0, options=LMOptions(max_iter=200, damping_init=1e-9))
        assert res.status.converged
        costs = res.costs
        assert np.all(np.diff(costs) <= 0.0)
        for it, f_trial in zip(res.log, trials[1:]):
            assert it.accepted == (f_trial < it.cost)
        rejected += sum(not it.accepted for it in res.log)
    assert rejected > 0


def test_wrong_gradient_never_moves_uphill():
    # derivatives that point uphill: every trial is worse, so the solver must stay at x0
    def fun(x):
        r, J = rosenbrock(x)
        return r, -J

    x0 = np.array([-1.2, 1.0])
    res = minimize(fun, x0)
    assert res.status in (Status.NO_IMPROVEMENT, Status.DAMPING_OVERFLOW)
    np.testing.assert_array_equal(res.x, x0)
    assert not any(it.accepted for it in res.log)


def test_normal_form_equals_residual_form():
    a = minimize(rosenbrock, [-1.2, 1.0])
    b = minimize(as_normal(rosenbrock), [-1.2, 1.0], form="normal")
    assert a.status is b.status and a.iterations == b.iterations
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a.costs, b.costs, rtol=1e-12, atol=1e-300)


def test_sphere_manifold():
    # the unit vector that best fits noisy directions: minimise Σ |x - a_j|² over |x| = 1 (answer: mean / |mean|)
    rng = np.random.default_rng(1)
    a = rng.normal([0.3, -0.5, 0.8], 0.2, size=(20, 3))

    def basis(x):
        ref = np.array([1.0, 0, 0]) if abs(x[0]) < 0.8 else np.array([0, 1.0, 0])
        e1 = np.cross(x, ref)
        e1 /= np.linalg.norm(e1)
        return np.stack([e1, np.cross(x, e1)], axis=1)

    def fun(x):
        r = (x[None] - a).ravel()
        J = np.tile(basis(x), (len(a), 1))
        return r, J

    def retract(x, d):
        y = x + basis(x) @ d
        return y / np.linalg.norm(y)

    res = minimize(fun, np.array([0.0, 0.0, -1.0 + 1e-3]) / np.linalg.norm([0, 0, -1 + 1e-3]), retract=retract, block=2,
                   options=LMOptions(max_step=0.5))
    target = a.mean(axis=0) / np.linalg.norm(a.mean(axis=0))
    assert res.status.converged
    np.testing.assert_allclose(res.x, target, atol=1e-9)
    assert abs(np.linalg.norm(res.x) - 1) < 1e-14
    assert max(it.step_norm for it in res.log) <= 0.5 + 1e-15


def test_max_iter_status():
    res = minimize(rosenbrock, [-1.2, 1.0], options=LMOptions(max_iter=3))
    assert res.status is Status.MAX_ITER and res.iterations == 3 and not res.status.converged


def test_non_finite_start():
    res = minimize(lambda x: (np.array([np.nan, 1.0]), np.eye(2)), [0.0, 0.0])
    assert res.status is Status.NON_FINITE and res.iterations == 0


def test_non_finite_trial_is_rejected():
    # the cost is finite only for x < 0.5: a step into the non-finite region is rejected, not taken
    def fun(x):
        r = np.array([x[0] - 2.0]) if x[0] < 0.5 else np.array([np.inf])
        return r, np.array([[1.0]])

    res = minimize(fun, [0.0])
    assert np.all(np.isfinite(res.x)) and res.x[0] < 0.5
    assert not res.log[0].accepted and np.isnan(res.log[0].gain)


def test_flat_problem():
    res = minimize(lambda x: (np.ones(3), np.zeros((3, 2))), [0.3, 0.4])
    assert res.status is Status.GRAD_TOL and res.iterations == 0
    np.testing.assert_array_equal(res.x, [0.3, 0.4])


def test_exact_fit_and_linear_problem():
    A = np.array([[2.0, 1.0], [0.0, 3.0], [1.0, -1.0]])
    b = A @ np.array([0.7, -0.2])
    res = minimize(lambda x: (A @ x - b, A), [5.0, 5.0])
    assert res.status is Status.ZERO_COST
    np.testing.assert_allclose(res.x, [0.7, -0.2], atol=1e-12)


def test_prior_pulls_to_the_posterior_mean():
    # linear Gaussian: the minimiser of ½|Ax-b|² + ½|x-μ|²_P is (AᵀA + P)^-1 (Aᵀb + Pμ)
    A = np.array([[1.0, 0.0], [1.0, 1.0]])
    b = np.array([1.0, 2.0])
    P, mu = np.diag([4.0, 0.5]), np.array([0.0, 3.0])
    res = minimize(lambda x: (A @ x - b, A), [0.0, 0.0], prior=Prior(mu, P))
    np.testing.assert_allclose(res.x, np.linalg.solve(A.T @ A + P, A.T @ b + P @ mu), atol=1e-10)
    np.testing.assert_allclose(res.hessian, A.T @ A + P)


def test_bad_arguments():
    with pytest.raises(InputError):
        minimize(rosenbrock, [0.0, 0.0], form="dense")  # pyright: ignore[reportArgumentType]
    with pytest.raises(InputError):
        minimize(rosenbrock, [0.0, 0.0], block=3)
    with pytest.raises(InputError):
        LMOptions(max_iter=0)


def test_indefinite_hessian_falls_back_and_never_goes_uphill():
    # a caller's H that is not positive semidefinite (here -I): the Cholesky solve fails, the general solve serves
    def fun(x):
        return 0.5 * float(x @ x), x.copy(), -np.eye(2)

    res = minimize(fun, [1.0, -2.0], form="normal", options=LMOptions(max_iter=30))
    assert res.cost <= 0.5 * 5.0 and np.all(np.diff(res.costs) <= 0.0)


def test_model_tol_skips_only_a_step_that_cannot_matter():
    """``model_tol``: after a trusted accepted step, a step whose predicted decrease is below ``model_tol`` of the cost
    is not tried (one evaluation fewer on a noisy fit, the same minimum to round-off); a zero-residual fit still goes
    to its exact minimum."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 2.0, 40)
    y = 1.5 * np.exp(-0.8 * t) + rng.normal(scale=0.02, size=t.size)

    def fit(x):
        e = np.exp(x[1] * t)
        return x[0] * e - y, np.stack([e, x[0] * t * e], axis=1)

    a = minimize(fit, [1.0, -0.5], options=LMOptions(cost_tol=1e-14))
    b = minimize(fit, [1.0, -0.5], options=LMOptions(cost_tol=1e-14, model_tol=1e-14))
    assert a.status.converged and b.status is Status.COST_TOL
    assert b.evaluations == a.evaluations - 1 and b.evaluations == b.iterations + 1
    assert abs(b.cost - a.cost) <= 1e-13 * a.cost
    np.testing.assert_allclose(b.x, a.x, rtol=1e-7)
    r = minimize(rosenbrock, [-1.2, 1.0], options=LMOptions(max_iter=200, model_tol=1e-14))
    assert r.cost < 1e-20 and np.allclose(r.x, [1.0, 1.0], atol=1e-8)
    with pytest.raises(InputError):
        LMOptions(model_tol=-1.0)


@pytest.mark.parametrize("prior", [None, Prior(np.array([0.5, 0.5]), np.eye(2) * 0.1)])
def test_cost_only_last_trial_ends_where_the_full_evaluation_does(prior):
    # the last trial max_iter allows evaluated by `cost` alone: the same points (no cost ties on Rosenbrock), `fun`
    # called once less, the result's derivatives those of the point the last trial started from
    for max_iter in (1, 3, 6):
        opts = LMOptions(max_iter=max_iter)
        full = minimize(rosenbrock, [-1.2, 1.0], options=opts, prior=prior)
        calls = []

        def fun(x):
            calls.append(x)
            return rosenbrock(x)

        def cost(x):
            r, _ = rosenbrock(x)
            return 0.5 * float(r @ r)

        lean = minimize(fun, [-1.2, 1.0], options=opts, prior=prior, cost=cost)
        np.testing.assert_array_equal(lean.x, full.x)
        assert lean.cost == full.cost and lean.status is full.status and lean.iterations == full.iterations
        assert [it.accepted for it in lean.log] == [it.accepted for it in full.log]
        assert lean.evaluations == full.evaluations
        assert len(calls) == full.evaluations - (full.iterations == max_iter)
        if full.iterations == max_iter:  # the gradient of the point the last trial started from
            assert np.linalg.norm(lean.gradient) == pytest.approx(full.log[-1].grad_norm, rel=1e-12)
