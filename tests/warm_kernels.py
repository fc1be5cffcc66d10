"""Build numba's on-disk cache of the compiled kernels before the test suite runs (``tests/conftest.py``).

On an empty cache the kernels cost minutes of compiling, and the suite's two pytest-xdist workers would each
compile the same kernels at the same time (numba has no lock between processes, so both pay). Instead the
main process runs this module once per part, the parts in parallel: each part calls the public estimators on a
small synthetic log so that one set of kernels compiles and lands in the cache, and the workers then load
them. The parts are split by compile cost (CPU seconds on an empty cache, 2-core machine): ``observer`` the
observer's compiled cycle (~150 s) with the tracker's compiled kinematics; ``batch`` the identification, the
window estimator's rollout and presence tests, the evaluation, the landscape and the tree kinematics (~120 s).

Nothing here is checked: a kernel this misses, or a new argument type, is compiled by the first test that calls
it, as without the warm-up. Usage: ``python tests/warm_kernels.py observer|batch``.
"""

from __future__ import annotations

import sys

import numpy as np


def _scene_and_log(noise: float):
    from kincontact import Ellipsoid, Scene, Sphere, synthetic_log

    sc = Scene.uniform([Sphere(0.01), Ellipsoid([0.012, 0.009, 0.015]), Sphere(0.012)], "rolling_twist")
    log, truth = synthetic_log(sc, m=40, rng=0, noise=noise)
    return sc, log, truth


def observer() -> None:
    """The compiled observer cycle (u0 given: no batch identification) and the tracker's compiled kinematics."""
    import kincontact as kc
    from kincontact.hands.chain import dlr_hand_ii

    sc, log, truth = _scene_and_log(noise=0.01)
    kc.observe(log, sc, u0=truth["u"])
    hand = dlr_hand_ii()
    tr = kc.Tracker(hand, u0=np.zeros((hand.n, 2)))
    q0 = 0.5 * (hand.lower + hand.upper)
    for j in range(60):  # past the 40 samples of noise estimation before the first estimate
        t = 0.01 * j
        tr.update(t, q0 + 0.05 * np.sin(2 * np.pi * t + np.arange(hand.nq)), 0.1 * np.cos(2 * np.pi * t + np.arange(hand.nq)))


def batch() -> None:
    """Identification (cold start and its statistics), the window estimator, the evaluation, the landscape's grid,
    a hand's tree kinematics."""
    import kincontact as kc
    from kincontact.hands.chain import dlr_hand_ii
    from kincontact.measure import Problem, evaluate

    sc, log, truth = _scene_and_log(noise=0.0)
    kc.identify(log, sc)
    kc.estimate_window(log, sc)
    evaluate(Problem.from_log(log, sc), np.asarray(truth["s"])[None])
    kc.landscape(log, sc, truth["u"], resolution=3)
    hand = dlr_hand_ii()
    t = np.arange(10) * 0.01
    q = 0.5 * (hand.lower + hand.upper) + 0.1 * np.sin(2 * np.pi * t[:, None] + np.arange(hand.nq))
    hand.fingertip_log(kc.JointLog(t, hand.joint_names, q, np.gradient(q, t, axis=0)))


PARTS = {"observer": observer, "batch": batch}

if __name__ == "__main__":
    PARTS[sys.argv[1]]()
