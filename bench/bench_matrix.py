"""The scenario matrix (issue 9): the default estimator, as a user runs it, on MuJoCo logs over many cells and seeds.

    python bench/bench_matrix.py --out out/matrix              # the full matrix, seeds 0-9 (about an hour on 2 idle cores)
    python bench/bench_matrix.py --out out/matrix --held-out   # seeds 5-9 only
    python bench/bench_matrix.py --out out/matrix --quick      # 4 cells, seeds 0 and 5, 3.5 s runs (iterating)
    python bench/bench_matrix.py --out out/m --cells "base,never touches,lift-off + noise 1e-3" --seeds 5,6 --duration 4
    python bench/bench_matrix.py --out out/m --cells "DLR hand,DLR hand + noise 1e-3" --seeds 0,1,2,3,4   # the second hand

Prints the table with the tuning seeds (0-4) and the held-out seeds (5-9) apart; writes matrix.txt, matrix.json
and worst_<cell>.png into --out; progress on stderr. Timings depend on the machine's load.
"""

from __future__ import annotations

import argparse
import os
import sys

# one BLAS thread per worker process: the workers already use the cores
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def main(argv=None) -> int:
    from kincontact.errors import KinContactError
    from kincontact.sim.matrix import HELD_OUT_SEEDS, TUNING_SEEDS, run_matrix, select_cells

    p = argparse.ArgumentParser(description=(__doc__ or "The scenario matrix").splitlines()[0])
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --out")
    p.add_argument("--quick", action="store_true", help="4 cells, seeds 0 and 5, 3.5 s of log per run")
    p.add_argument("--held-out", action="store_true", help="seeds 5-9 only")
    p.add_argument("--seeds", help="comma-separated seeds (default 0-9)")
    p.add_argument("--cells", help="comma-separated cell names (default: all; see kincontact.sim.matrix.default_cells)")
    p.add_argument("--duration", type=float, help="seconds of log per run (default 5, --quick 3.5)")
    p.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    p.add_argument("--method", default="window", choices=("window", "observer"))
    p.add_argument("--plots", type=int, default=4, help="plots of the worst cells")
    a = p.parse_args(argv)
    try:
        cells = select_cells(a.cells, a.quick)
    except KinContactError as exc:
        print(f"bench_matrix: error: {exc}", file=sys.stderr)
        return 2
    seeds = (0, 5) if a.quick else TUNING_SEEDS + HELD_OUT_SEEDS
    if a.held_out:
        seeds = HELD_OUT_SEEDS
    if a.seeds:
        seeds = tuple(int(s) for s in a.seeds.split(","))
    duration = a.duration if a.duration is not None else (3.5 if a.quick else 5.0)
    try:
        text = run_matrix(a.out, cells, seeds, duration=duration, workers=a.workers, overwrite=a.overwrite, plots=a.plots, method=a.method)
    except KinContactError as exc:
        print(f"bench_matrix: error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
