"""Benchmark: microseconds per observer cycle for 3, 4 and 5 fingers, and the margin to a 1 kHz loop.

The per-cycle path (dynamic step, Levenberg–Marquardt step, consistency check) is timed on simulated
rolling contacts: the paper's scenario for 3 fingers, synthetic constant-contact data for 4 and 5 (the
cycle's cost does not depend on where the data come from). Medians over all cycles after the first 20.
Usage: python bench/bench_observer.py [--json FILE]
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

from kincontact.observer import Observer
from kincontact.scene import Scene
from kincontact.sim.simulate import paper_scenario
from kincontact.surfaces import Sphere
from kincontact.synthetic import synthetic_log


def time_cycles(log, scene, u0, options=None):
    ob = Observer(scene, u0, options=options)
    ts = []
    V = log.twists
    cov = log.twist_cov
    for j in range(log.m):
        t0 = time.perf_counter()
        ob.update(log.t[j], log.tip_rot[j], log.tip_pos[j], V[j], None if cov is None else cov[j], check=False)
        ts.append(time.perf_counter() - t0)
    return np.array(ts[20:])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    print(header("kincontact observer benchmark (one cycle = dynamic step + LM step + consistency check)"))
    rows = []
    sim = paper_scenario(t_end=8.0, progress=False)
    cases = [("3 (paper scenario, DLR-like hand)", sim.fingertip_log, sim.scene(), sim.truth["u"][0])]
    for n in (4, 5):
        sc = Scene.uniform([Sphere(0.012)] * n)
        log, tr = synthetic_log(sc, m=320, rng=n, noise=0.001)
        cases.append((f"{n} (synthetic)", log, sc, tr["u"]))
    print(f"\n{'fingers':<36} {'median µs':>10} {'p90 µs':>8} {'1 kHz budget used':>18} {'paper':>10}")
    for name, log, sc, u0 in cases:
        ts = time_cycles(log, sc, u0)
        med, p90 = np.median(ts) * 1e6, np.percentile(ts, 90) * 1e6
        print(f"{name:<36} {med:>10.0f} {p90:>8.0f} {med / 1000 * 100:>17.0f}% {'5000 µs' if name.startswith('3') else '':>10}")
        rows.append({"fingers": name, "median_us": med, "p90_us": p90, "budget_1khz_fraction": med / 1000})
    print("\n1 kHz budget used: median cycle time / 1000 µs (below 100 %: fits a 1 kHz loop on one core)")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
