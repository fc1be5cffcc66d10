"""Benchmark: ``measure.evaluate`` per call, compiled (numba) kernel against the numpy reference.

The shapes the estimators use: the observer (one estimate, one sample, 3–5 fingers, with the Gauss–Newton
blocks and without), the window estimator's rollout step (a batch of G = D + 1 estimates, one sample, no
Jacobian), batch identification (one estimate, m = 100 and 1000 samples, with the blocks). Rolling spheres
and a mixed row (ellipsoid, capsule, sphere; rolling, rolling with twist, sliding). Medians over repeats,
both kernels in the same run. With ``--compile`` also the first-call compile time of the kernels from an
empty numba cache and the load time from a warm one (fresh processes).
Usage: python bench/bench_kernels.py [--compile] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header, machine

from kincontact.kernels import ENV
from kincontact.measure import Problem, evaluate, retract
from kincontact.scene import Scene
from kincontact.surfaces import Capsule, Ellipsoid, Sphere
from kincontact.synthetic import synthetic_log

MIXED = ([Ellipsoid([0.008, 0.010, 0.014]), Capsule(0.011, 0.012), Sphere(0.012)], ("rolling", "rolling_twist", "sliding"))


def _case(n, m, G, mixed=False):
    if mixed:
        sc = Scene(("a", "b", "c"), *MIXED)
    else:
        sc = Scene.uniform([Sphere(0.012)] * n, "rolling")
    log, tr = synthetic_log(sc, m=m, rng=n + m, noise=0.001)
    pb = Problem.from_log(log, sc)
    s = retract(np.repeat(tr["s"][None], G, 0), np.random.default_rng(0).normal(scale=0.02, size=(G, sc.n, 2)))
    return pb, s


def _median_us(fn, budget_s: float = 0.4, max_reps: int = 2000) -> float:
    fn()
    ts = []
    t_end = time.perf_counter() + budget_s
    while len(ts) < 5 or (time.perf_counter() < t_end and len(ts) < max_reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) * 1e6


_COLD = """
import time, numpy as np
t0 = time.perf_counter()
from kincontact.measure import Problem, evaluate, _pinv_sym
from kincontact.scene import Scene
from kincontact.surfaces import Sphere
from kincontact.synthetic import synthetic_log
t_imp = time.perf_counter() - t0
sc = Scene.uniform([Sphere(0.012)] * 3, "rolling")
log, tr = synthetic_log(sc, m=2, rng=0)
pb = Problem.from_log(log, sc)
t0 = time.perf_counter(); c0 = time.process_time()
evaluate(pb, tr["s"][None])
t_ev, c_ev = time.perf_counter() - t0, time.process_time() - c0
t0 = time.perf_counter(); c0 = time.process_time()
_pinv_sym(np.eye(6))
t_pi, c_pi = time.perf_counter() - t0, time.process_time() - c0
print(t_imp, t_ev, c_ev, t_pi, c_pi)
"""


def compile_times() -> list[tuple[str, list[float]]]:
    """First-call times (s) in fresh processes: from an empty numba cache, then from the cache it wrote."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        env.pop(ENV, None)
        for label in ("empty cache (compile)", "warm cache (load)"):
            r = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True, text=True, check=True)
            out.append((label, [float(x) for x in r.stdout.split()]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--compile", action="store_true", help="also time the first call from an empty numba cache")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    print(header("kincontact kernel benchmark (measure.evaluate per call: compiled numba kernel vs numpy reference)"))
    cases = []
    for n in (3, 4, 5):
        cases.append((f"observer n={n}, G=1, m=1, with J^T J", n, 1, 1, {}, False))
        cases.append((f"observer n={n}, G=1, m=1, cost only", n, 1, 1, {"jacobian": False}, False))
    for n, G in ((3, 8), (4, 10), (5, 12)):
        cases.append((f"window rollout n={n}, G={G}, m=1, cost only", n, 1, G, {"jacobian": False}, False))
    for m in (100, 1000):
        cases.append((f"identify n=3, G=1, m={m}, with J^T J", 3, m, 1, {}, False))
    cases.append(("mixed surfaces/types n=3, G=1, m=1, J^T J", 3, 1, 1, {}, True))
    cases.append(("mixed surfaces/types n=3, G=1, m=100, J^T J", 3, 100, 1, {}, True))
    old = os.environ.get(ENV)
    rows = []
    print(f"\n{'case':<46} {'numba µs':>10} {'numpy µs':>10} {'speed-up':>9}")
    try:
        for name, n, m, G, kw, mixed in cases:
            pb, s = _case(n, m, G, mixed)
            t = {}
            for be in ("numba", "numpy"):
                os.environ[ENV] = be
                t[be] = _median_us(lambda: evaluate(pb, s, **kw), budget_s=0.3 if m < 1000 else 1.0)
            print(f"{name:<46} {t['numba']:>10.1f} {t['numpy']:>10.1f} {t['numpy'] / t['numba']:>8.1f}x")
            rows.append({"case": name, "numba_us": t["numba"], "numpy_us": t["numpy"]})
    finally:
        if old is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = old
    comp = []
    if args.compile:
        print("\nfirst call in a fresh process (evaluate: its kernel and helpers; pinv: the pseudo-inverse kernel)")
        print(f"{'numba cache':<24} {'import s':>9} {'evaluate s':>11} {'(cpu s)':>8} {'pinv s':>8} {'(cpu s)':>8}")
        for label, (t_imp, t_ev, c_ev, t_pi, c_pi) in compile_times():
            print(f"{label:<24} {t_imp:>9.2f} {t_ev:>11.2f} {c_ev:>8.2f} {t_pi:>8.2f} {c_pi:>8.2f}")
            comp.append({"cache": label, "import_s": t_imp, "evaluate_s": t_ev, "evaluate_cpu_s": c_ev, "pinv_s": t_pi, "pinv_cpu_s": c_pi})
    print("\nmedians of wall-clock time per call; the machine is shared, so expect noise between runs")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(), "rows": rows, "compile": comp}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
