"""Benchmark: batch identification (3 fingers, rolling with twist) against scipy.optimize.least_squares.

Prints, in one run and on the same data: µs per landscape point (paper: 1 ms on a 195 MHz R10K), and
the time of a batch identification for m = 10, 100, 1000 samples — kincontact from the same initial guess
as the baseline (warm) and from no guess (cold start) — next to least_squares over all unknowns with a
finite-difference Jacobian, with and without a sparsity pattern. Medians of repeated runs.
Usage: python bench/bench_identify.py [--json FILE] [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header, machine

from kincontact import _baseline
from kincontact.identify import identify
from kincontact.landscape import landscape
from kincontact.measure import Problem
from kincontact.scene import Scene
from kincontact.surfaces import Sphere
from kincontact.synthetic import synthetic_log


def timed(f, reps, budget=None):
    ts, out = [], None
    t_start = time.perf_counter()
    for _ in range(reps):
        t0 = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t0)
        if budget and time.perf_counter() - t_start > budget:
            break
    return float(np.median(ts)), out, len(ts)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    sc = Scene.uniform([Sphere(0.012)] * 3, "rolling_twist")
    rows = []
    print(header("kincontact identification benchmark (3 fingers, spheres r = 12 mm, rolling with twist)"))

    # landscape: one motion, as fig. 7
    log1, tr1 = synthetic_log(sc, m=1, rng=0)
    res_pts = 101 if args.quick else 201
    t_ls, _, _ = timed(lambda: landscape(log1, sc, tr1["u"], resolution=res_pts), 3)
    us_pt = t_ls / res_pts**2 * 1e6
    print(f"\nlandscape, 1 sample, {res_pts}x{res_pts} grid: {us_pt:.2f} µs per point (paper: 1000 µs on a 195 MHz R10K)")

    print(f"\n{'m':>5} {'solver':<34} {'median time':>12} {'error [µm]':>11} {'cost':>12} {'speed-up':>9}")
    ms = (10, 100) if args.quick else (10, 100, 1000)
    for m in ms:
        log, tr = synthetic_log(sc, m=m, rng=m, noise=0.002)
        pb = Problem.from_log(log, sc)
        u0 = tr["u"] + np.deg2rad(5.0)
        reps = 20 if m <= 100 else 5
        entries = []
        t, res, _ = timed(lambda: identify(log, sc, u0=u0), reps)
        entries.append(("kincontact (warm, same u0)", t, res.contact_point_tip, res.cost))
        t, res, _ = timed(lambda: identify(log, sc), max(3, reps // 4))
        entries.append(("kincontact (cold start, no u0)", t, res.contact_point_tip, res.cost))
        t, (u, out), _ = timed(lambda: _baseline.solve(pb, u0, use_sparsity=True), 3 if m <= 100 else 1)
        entries.append(("least_squares + sparsity", t, _points(sc, u), 2 * out.cost))
        if m <= 100:
            t, (u, out), _ = timed(lambda: _baseline.solve(pb, u0, use_sparsity=False), 1 if m == 100 else 3)
            entries.append(("least_squares dense", t, _points(sc, u), 2 * out.cost))
        best_ls = min(e[1] for e in entries if e[0].startswith("least"))
        for name, t, pts, cost in entries:
            err = np.linalg.norm(pts - tr["contact_point_tip"], axis=-1).max() * 1e6
            speed = best_ls / t
            print(f"{m:>5} {name:<34} {t * 1e3:>9.2f} ms {err:>11.3f} {cost:>12.5e} {speed:>8.1f}x")
            rows.append(
                {
                    "m": m,
                    "solver": name,
                    "seconds": t,
                    "max_point_error_m": err * 1e-6,
                    "cost": cost,
                    "speedup_vs_best_least_squares": speed,
                }
            )
        if m == 1000:
            print(
                f"{m:>5} {'least_squares dense':<34} {'skipped':>12}  (15006 unknowns: "
                "one finite-difference Jacobian alone takes 15006 residual evaluations)"
            )
    print("\nspeed-up: time of the fastest least_squares variant in this run divided by the solver's time")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "landscape_us_per_point": us_pt, "rows": rows}, indent=2))


def _points(sc, u):
    from kincontact.surfaces import direction_from_params

    s = direction_from_params(u)
    return np.stack([sf.point(s[i]) for i, sf in enumerate(sc.surfaces)])


if __name__ == "__main__":
    main()
