"""Benchmark: batch identification (3 fingers, spheres, rolling with twist) and the landscape, against the
issue's targets and against scipy.optimize.least_squares, in one run.

Prints the machine and its load, then each target next to its measured median with the compiled kernels
(numba, the default) and with the numpy reference kernels (``KINCONTACT_KERNELS=numpy``) side by side, and
the baseline: ``least_squares`` over all unknowns (chart parameters, object twists, contact velocities)
with a finite-difference Jacobian and its sparsity pattern, started 5° from the truth (kincontact's warm
start gets the same initial guess; its cold start none). Then the scaling in the number of samples. Times
are medians of repeated wall-clock runs with one BLAS thread; on a shared machine they are noisy (the
load average is printed), the CPU time of the process is printed next to them.
Usage: python bench/bench_identify.py [--json FILE] [--quick]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one BLAS thread, before numpy loads
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header, machine  # noqa: E402

from kincontact import _baseline  # noqa: E402
from kincontact.identify import identify, normal_terms  # noqa: E402
from kincontact.kernels import ENV  # noqa: E402
from kincontact.kernels_identify import prepare  # noqa: E402
from kincontact.landscape import landscape  # noqa: E402
from kincontact.measure import Problem  # noqa: E402
from kincontact.scene import Scene  # noqa: E402
from kincontact.surfaces import Sphere, direction_from_params  # noqa: E402
from kincontact.synthetic import synthetic_log  # noqa: E402

TARGETS = {"landscape_us": 1.0, "warm_100_ms": 2.0, "warm_1000_ms": 15.0, "cold_speedup": 20.0}


def timed(f, reps, budget=None):
    """Median wall and CPU seconds of ``reps`` calls of ``f`` (fewer once ``budget`` seconds are spent), and the last result."""
    wall, cpu, out = [], [], None
    start = time.perf_counter()
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        out = f()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        if budget and time.perf_counter() - start > budget:
            break
    return float(np.median(wall)), float(np.median(cpu)), out


def with_kernels(name, f):
    os.environ[ENV] = name
    try:
        return f()
    finally:
        os.environ.pop(ENV, None)


def points(sc, u):
    s = direction_from_params(u)
    return np.stack([sf.point(s[i]) for i, sf in enumerate(sc.surfaces)])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and no m = 1000 baseline")
    args = ap.parse_args(argv)
    sc = Scene.uniform([Sphere(0.012)] * 3, "rolling_twist")
    print(header("kincontact identification benchmark (3 fingers, spheres r = 12 mm, rolling with twist)"))
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; one BLAS thread; times: median wall (median CPU)")
    res_rows = {}

    # warm the compiled kernels (numba's on-disk cache; the first call of a session loads them)
    log_w, tr_w = synthetic_log(sc, m=20, rng=0, noise=0.002)
    identify(log_w, sc)
    landscape(log_w, sc, tr_w["u"], resolution=3)

    # landscape: one sample, as fig. 7
    log1, tr1 = synthetic_log(sc, m=1, rng=0)
    res_pts = 101 if args.quick else 201
    ls = {}
    for kern in ("numba", "numpy"):
        w, c, _ = with_kernels(kern, lambda: timed(lambda: landscape(log1, sc, tr1["u"], resolution=res_pts), 3 if kern == "numba" else 1))
        ls[kern] = (w / res_pts**2 * 1e6, c / res_pts**2 * 1e6)
    res_rows["landscape_us_per_point"] = ls

    # identification at m = 100 and 1000: warm (u0 5° off), cold (no u0), least_squares + sparsity from the same u0
    ident = {}
    for m in (100, 1000):
        log, tr = synthetic_log(sc, m=m, rng=m, noise=0.002)
        pb = Problem.from_log(log, sc)
        u0 = tr["u"] + np.deg2rad(5.0)
        row = {}
        for kern in ("numba", "numpy"):
            reps = (20 if m == 100 else 7) if kern == "numba" else 3
            w, c, r = with_kernels(kern, lambda: timed(lambda: identify(log, sc, u0=u0), reps))
            row[f"warm_{kern}"] = (w, c, float(np.linalg.norm(r.contact_point_tip - tr["contact_point_tip"], axis=-1).max()))
            w, c, r = with_kernels(kern, lambda: timed(lambda: identify(log, sc), max(3, reps // 2) if kern == "numba" else 1))
            row[f"cold_{kern}"] = (w, c, float(np.linalg.norm(r.contact_point_tip - tr["contact_point_tip"], axis=-1).max()))
        if not (args.quick and m == 1000):
            w, c, (u, _) = timed(lambda: _baseline.solve(pb, u0, use_sparsity=True), 3 if m == 100 else 1)
            row["least_squares"] = (w, c, float(np.linalg.norm(points(sc, u) - tr["contact_point_tip"], axis=-1).max()))
        ident[m] = row
    res_rows["identify"] = {str(k): v for k, v in ident.items()}

    def fmt(v, unit, scale):
        return f"{v[0] * scale:8.2f} {unit} ({v[1] * scale:.2f})"

    print(f"\n{'target':<46} {'goal':>10} {'compiled':>22} {'numpy kernels':>22} {'least_squares':>22}")
    lc, ln = ls["numba"], ls["numpy"]
    print(f"{'landscape point (1 sample)':<46} {'<= 1.0 µs':>10} {lc[0]:10.2f} µs ({lc[1]:.2f}) {ln[0]:10.2f} µs ({ln[1]:.2f}) {'':>22}")
    for m, goal in ((100, 2.0), (1000, 15.0)):
        r = ident[m]
        ls_txt = fmt(r["least_squares"], "ms", 1e3) if "least_squares" in r else "skipped"
        print(f"{f'identify m = {m}, warm (u0 5° off)':<46} {f'<= {goal:g} ms':>10} {fmt(r['warm_numba'], 'ms', 1e3):>22} "
              f"{fmt(r['warm_numpy'], 'ms', 1e3):>22} {ls_txt:>22}")
    for m in (100, 1000):
        r = ident[m]
        cold = f"identify m = {m}, cold start (no u0)"
        print(f"{cold:<46} {'':>10} {fmt(r['cold_numba'], 'ms', 1e3):>22} {fmt(r['cold_numpy'], 'ms', 1e3):>22}")
    r = ident[1000]
    if "least_squares" in r:
        sp_w = r["least_squares"][0] / r["cold_numba"][0]
        sp_c = r["least_squares"][1] / r["cold_numba"][1]
        sp_n = r["least_squares"][0] / r["cold_numpy"][0]
        print(f"{'cold start m = 1000 vs least_squares + sparsity':<46} {'>= 20x':>10} {sp_w:13.1f}x ({sp_c:.1f}) {sp_n:13.1f}x")
        res_rows["cold_speedup_vs_least_squares"] = {"wall": sp_w, "cpu": sp_c, "numpy_wall": sp_n}
    print("\nlargest contact point error [µm] (noise 0.002, same data):")
    for m in (100, 1000):
        r = ident[m]
        print(f"  m = {m:>4}: " + ", ".join(f"{k} {v[2] * 1e6:.2f}" for k, v in r.items()))

    # where the time goes (compiled, warm): building the problem, one evaluation of the normal equations (cost, JᵀJ,
    # Jᵀe: what each solver iteration costs; iterations + 1 of them), and the rest (the result's final evaluation
    # without derivatives, fit statistics, contact velocities, identifiability report, solver overhead)
    print(f"\nwhere the time goes (compiled, warm, u0 5° off; min of repeats):\n{'m':>6} {'identify':>10} {'from_log':>10} "
          f"{'1 evaluation':>13} {'per sample':>11} {'iterations':>10} {'rest':>9}")
    parts = []
    for m in (100, 1000):
        log, tr = synthetic_log(sc, m=m, rng=m, noise=0.002)
        pb = Problem.from_log(log, sc)
        prep = prepare(pb)
        s0 = direction_from_params(tr["u"] + np.deg2rad(5.0))[None]
        best = lambda f, k=15: min(timed(f, 1)[0] for _ in range(k))  # noqa: E731
        t_id = best(lambda: identify(log, sc, u0=tr["u"] + np.deg2rad(5.0)))
        t_pb = best(lambda: Problem.from_log(log, sc))
        t_ev = best(lambda: normal_terms(pb, s0, True, prep))
        its = identify(log, sc, u0=tr["u"] + np.deg2rad(5.0)).iterations
        rest = t_id - t_pb - (its + 1) * t_ev
        parts.append({"m": m, "identify": t_id, "from_log": t_pb, "evaluation": t_ev, "iterations": its, "rest": rest})
        print(f"{m:>6} {t_id * 1e3:7.2f} ms {t_pb * 1e3:7.2f} ms {t_ev * 1e3:10.3f} ms {t_ev / m * 1e6:8.2f} µs {its:>10} "
              f"{rest * 1e3:6.2f} ms")
    res_rows["breakdown"] = parts

    # scaling in the number of samples (compiled, warm): time per sample should be flat
    print(f"\nscaling (compiled, warm, u0 5° off):\n{'m':>6} {'median':>12} {'per sample':>14}")
    scal = []
    for m in (30, 100, 300, 1000, 3000) if not args.quick else (30, 100, 300):
        log, tr = synthetic_log(sc, m=m, rng=m + 1, noise=0.002)
        u0 = tr["u"] + np.deg2rad(5.0)
        w, c, _ = timed(lambda: identify(log, sc, u0=u0), 9 if m <= 300 else 5, budget=10.0)
        scal.append({"m": m, "wall": w, "cpu": c})
        print(f"{m:>6} {w * 1e3:9.2f} ms {w / m * 1e6:11.2f} µs  (CPU {c * 1e3:.2f} ms)")
    res_rows["scaling"] = scal
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "targets": TARGETS, **res_rows}, indent=2, default=float))


if __name__ == "__main__":
    main()
