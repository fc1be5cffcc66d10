"""Validation benchmark: the Allegro hand in MuJoCo holds a rolling sphere and box; the estimators see joints only.

Runs :func:`kincontact.sim.reports.run_validation` (both objects, noise-free and with 1e-3 rad encoder noise by
default), prints the table with the machine noted and writes the PNG plots and ``summary.txt`` to the output
directory (default ``out/validate``; refuses a non-empty one unless ``--overwrite``).
Usage: python bench/bench_validate.py [--out DIR] [--overwrite] [--quick] [--noise 0,1e-3] [--objects sphere,box]
    [--drive follow|hand] [--seed N]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import header

from kincontact.errors import InputError
from kincontact.sim.reports import run_validation


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/validate", help="output directory (default out/validate)")
    ap.add_argument("--overwrite", action="store_true", help="write into a non-empty output directory")
    ap.add_argument("--quick", action="store_true", help="3 s of simulation instead of 8 s")
    ap.add_argument("--noise", default="0,1e-3", help="comma-separated encoder noise levels, rad (default 0,1e-3)")
    ap.add_argument("--objects", default="sphere,box")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--drive",
        choices=("follow", "hand"),
        default="follow",
        help="scene motion: object moved by a soft weld with the hand rolling along (follow, default) or rolled by the fingers (hand)",
    )
    args = ap.parse_args(argv)
    noise = tuple(float(x) for x in args.noise.split(","))
    objects = tuple(x.strip() for x in args.objects.split(",") if x.strip())
    title = header("kincontact MuJoCo validation (Allegro hand, joints only -> fingertip contacts)")
    t0 = time.perf_counter()
    try:
        text = run_validation(
            args.out,
            noise=noise,
            overwrite=args.overwrite,
            quick=args.quick,
            objects=objects,
            seed=args.seed,
            header=title,
            sim_kw=dict(drive=args.drive),
        )
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text)
    print(f"\nwall time {time.perf_counter() - t0:.1f} s; plots and summary.txt in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
