"""Benchmark: one observer cycle compiled and numpy, its scaling in fingers, and Tracker.update on the Allegro.

The cycle (dynamic step, consistency and presence tests, Levenberg–Marquardt correction, posterior) is timed
on synthetic rolling-contact data with twist covariances (as the joint-log pipeline gives them), compiled
(:mod:`kincontact.observer_kernels`) and with ``KINCONTACT_KERNELS=numpy`` (the reference), each next to its
target. ``Tracker.update`` (joint sample → kinematics → twists and covariance → cycle) is timed on the
Allegro (Pinocchio model) with the pieces of its time: the compiled tree kinematics it uses
(:mod:`kincontact.hands.compiled`, one numba call per sample) next to Pinocchio's calls (the reference).
Medians after a warm-up; one BLAS thread. The machine is shared: timings are noisy (see the load average printed).
Usage: python bench/bench_observer.py [--json FILE]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header, machine  # noqa: E402

from kincontact.observer import Observer  # noqa: E402
from kincontact.scene import Scene  # noqa: E402
from kincontact.surfaces import Capsule, Ellipsoid, Sphere  # noqa: E402
from kincontact.synthetic import synthetic_log  # noqa: E402

TARGETS_US = {3: 30.0, 5: 60.0}
GOAL_US = 20.0
TRACKER_TARGET_US = 60.0


def timed(fn, m: int, skip: int):
    """Medians of wall-clock and of this thread's CPU time (µs) over calls ``fn(j)``, ``j = 0..m-1``, after ``skip``.
    On a loaded machine the wall clock also counts the time other processes hold the core; the CPU time
    does not (it still pays for the caches they share)."""
    wall, cpu = [], []
    for j in range(m):
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        fn(j)
        wall.append(time.perf_counter_ns() - t0)
        cpu.append(time.thread_time_ns() - c0)
    w, c = np.array(wall[skip:]) / 1e3, np.array(cpu[skip:]) / 1e3
    return float(np.median(w)), float(np.percentile(w, 90)), float(np.median(c))


def time_cycles(log, scene, u0, backend: str, m: int):
    os.environ["KINCONTACT_KERNELS"] = backend
    ob = Observer(scene, u0)
    R, p, V, C = log.tip_rot, log.tip_pos, log.twists, log.twist_cov
    out = timed(lambda j: ob.update(log.t[j], R[j], p[j], V[j], C[j], check=False), m, 10)
    os.environ["KINCONTACT_KERNELS"] = "numba"
    return out


def scene_of(n: int) -> Scene:
    kinds = [Sphere(0.01), Ellipsoid([0.012, 0.009, 0.015]), Capsule(0.008, 0.01), Sphere(0.012), Sphere(0.009)]
    return Scene.uniform([kinds[i % len(kinds)] for i in range(n)], "rolling_twist")


def tracker_rows(rows: list) -> None:
    try:
        import kincontact as kc

        hand = kc.load_hand("allegro_right")
    except Exception as exc:  # noqa: BLE001  # any missing backend: say so and go on
        print(f"\nTracker.update on the Allegro: skipped ({type(exc).__name__}: {exc})")
        return
    from kincontact.logs import JointLog
    from kincontact.pipeline import joint_fingertip_log
    from kincontact.tracker import Tracker, TrackerOptions

    m, nq = 400, hand.nq
    t = np.arange(m) * 0.001
    rng = np.random.default_rng(0)
    q = 0.4 + 0.2 * np.sin(2 * np.pi * 1.5 * t[:, None] + rng.uniform(0, 6, nq)) + 1e-4 * rng.normal(size=(m, nq))
    log = JointLog(t, hand.joint_names, q, np.gradient(q, t, axis=0))
    qd = log.qd
    assert qd is not None
    _, noise = joint_fingertip_log(hand, JointLog(t[:50], hand.joint_names, q[:50], qd[:50]))
    u0 = np.tile(np.deg2rad([0.0, 60.0]), (hand.n, 1))
    print(f"\nTracker.update on the Allegro (Pinocchio, {hand.n} fingers, {nq} joints, 1 kHz joint samples; kinematics included)")
    print(f"{'variant':<66} {'median µs':>10} {'cpu µs':>8} {'target':>8}")
    for label, opt in (("batch-equal (joint-angle noise propagated, derivatives analytic)", TrackerOptions()),
                       ("angle_noise=False (kinematics only)", TrackerOptions(angle_noise=False))):
        tr = Tracker(hand, options=opt, u0=u0, noise=noise, keep=False)
        label = f"{label}{'' if tr.kinematics_compiled else ' [Pinocchio kinematics]'}"
        med, _, cpu = timed(lambda j, tr=tr: tr.update(float(t[j]), q[j], qd[j]), m, 20)
        print(f"{label:<66} {med:>10.1f} {cpu:>8.1f} {TRACKER_TARGET_US:>6.0f} µs")
        rows.append({"what": f"Tracker.update allegro {label}", "median_us": med, "cpu_us": cpu, "target_us": TRACKER_TARGET_US})
    # where the time goes: the hand's kinematics calls (Pinocchio's bindings cost per call) and the cycle
    from kincontact.hands.base import Hand

    q1, qd1 = q[0], qd[0]
    sc = Tracker(hand, u0=u0, noise=noise).scene
    ob = Observer(sc, u0)
    R1, p1, J1, K1 = hand.kinematics_with_derivatives(q1, qd1)
    V1 = J1 @ qd1
    C1 = (J1 * noise.qd_var) @ np.swapaxes(J1, -1, -2) + (K1 * noise.q_var) @ np.swapaxes(K1, -1, -2)
    R1, p1 = np.ascontiguousarray(R1), np.ascontiguousarray(p1)
    ck = hand.compiled_kinematics()
    qv, qdv = noise.q_var, noise.qd_var
    rows_ck = [] if ck is None else [
        ("  compiled kinematics: poses, twists, covariance (one call)", lambda j: ck.sample(q1, qd1, qdv, qv), 400),
        ("  compiled kinematics_with_derivatives(q, qd)", lambda j: ck.kinematics_with_derivatives(q1, qd1), 400),
    ]
    for label, fn, reps in (
        *rows_ck,
        ("  Pinocchio: hand.tip_poses(q) (forwardKinematics + frame placements)", lambda j: hand.tip_poses(q1), 200),
        ("  Pinocchio: hand.kinematics(q) (joint Jacobians + 4 frame Jacobians)", lambda j: hand.kinematics(q1), 200),
        ("  Pinocchio: kinematics_with_derivatives(q, qd) (analytic)", lambda j: hand.kinematics_with_derivatives(q1, qd1), 200),
        (f"  the same by central differences ({2 * nq + 1} Jacobians; before)",
         lambda j: Hand.kinematics_with_derivatives(hand, q1, qd1), 40),
        ("  observer cycle alone (4 fingers, compiled)", lambda j: ob.update(float(t[j]), R1, p1, V1, C1, check=False), 200),
    ):
        med, _, cpu = timed(fn, reps, 10)
        print(f"{label:<66} {med:>10.1f} {cpu:>8.1f}")
        rows.append({"what": label.strip(), "median_us": med, "cpu_us": cpu})


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    print(header("kincontact observer benchmark (one cycle = dynamic step + consistency/presence + LM correction + posterior)"))
    print(f"load average: {' '.join(f'{x:.1f}' for x in os.getloadavg())} (a shared machine: timings are noisy); "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    rows: list = []
    print(f"\n{'fingers':>7} {'compiled µs':>12} {'p90 µs':>8} {'cpu µs':>7} {'target':>8} {'goal':>6} "
          f"{'numpy µs':>10} {'cpu µs':>8} {'speed-up':>9}")
    for n in (2, 3, 4, 5, 6):
        sc = scene_of(n)
        log, tr = synthetic_log(sc, m=420, rng=n, noise=0.01)
        Observer(sc, tr["u"]).update(0.0, log.tip_rot[0], log.tip_pos[0], log.twists[0], log.twist_cov[0])  # compile / load
        med, p90, cpu = time_cycles(log, sc, tr["u"], "numba", 420)
        medn, _, cpun = time_cycles(log, sc, tr["u"], "numpy", 70)
        tgt = f"{TARGETS_US[n]:.0f} µs" if n in TARGETS_US else ""
        goal = f"{GOAL_US:.0f}" if n == 3 else ""
        print(f"{n:>7} {med:>12.1f} {p90:>8.1f} {cpu:>7.1f} {tgt:>8} {goal:>6} {medn:>10.0f} {cpun:>8.0f} {medn / med:>8.0f}x")
        rows.append({"fingers": n, "compiled_median_us": med, "compiled_p90_us": p90, "compiled_cpu_us": cpu,
                     "numpy_median_us": medn, "numpy_cpu_us": cpun, "target_us": TARGETS_US.get(n)})
    print("(cost per added finger: the difference between rows; the leave-one-out test grows with the subsets it visits)")
    tracker_rows(rows)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
