"""Joint logs as CSV text: a header row ``t,<joint>,...[,<joint>.vel,...]`` and one row per sample (``docs/formats.md``)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..logs import JointLog
from .checks import joint_log
from .files import atomic_write, check_log_file

__all__ = ["VEL_SUFFIX", "load_joint_csv", "save_joint_csv"]

#: Suffix of velocity columns in joint-log CSV files (column ``<joint>.vel``, rad/s).
VEL_SUFFIX = ".vel"


def load_joint_csv(path: Path) -> JointLog:
    check_log_file(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: a byte-order mark (spreadsheets) is skipped
            lines = [(i + 1, row) for i, row in enumerate(csv.reader(f))]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: cannot read as CSV ({exc})") from None
    lines = [
        (i, [c.strip() for c in row]) for i, row in lines if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")
    ]
    if not lines:
        raise InputError(f"{path}: empty CSV file (expected a header row 't,<joint>,...')")
    hline, header = lines[0]
    if header[0] != "t":
        raise InputError(f"{path}: line {hline}: the first column must be 't' (time in s), got {header[0]!r}")
    cols = header[1:]
    if len(set(header)) != len(header):
        dup = sorted({c for c in header if header.count(c) > 1})
        raise InputError(f"{path}: line {hline}: repeated column(s) {dup}")
    if any(not c for c in cols):
        raise InputError(f"{path}: line {hline}: empty column name")
    joints = [c for c in cols if not c.endswith(VEL_SUFFIX)]
    vel = [c for c in cols if c.endswith(VEL_SUFFIX)]
    for c in vel:
        if c[: -len(VEL_SUFFIX)] not in joints:
            raise InputError(f"{path}: velocity column {c!r} has no position column {c[: -len(VEL_SUFFIX)]!r}")
    if vel and len(vel) != len(joints):
        lack = [j for j in joints if j + VEL_SUFFIX not in vel]
        raise InputError(
            f"{path}: velocity columns must be given for all joints or none; missing {', '.join(x + VEL_SUFFIX for x in lack)}"
        )
    if not joints:
        raise InputError(f"{path}: line {hline}: no joint columns after 't'")
    rows = lines[1:]
    if not rows:
        raise InputError(f"{path}: no data rows (m = 0)")
    data = np.empty((len(rows), len(header)))
    for r, (ln, row) in enumerate(rows):
        if len(row) != len(header):
            raise InputError(f"{path}: line {ln}: expected {len(header)} values, got {len(row)}")
        for c, cell in enumerate(row):
            try:
                data[r, c] = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {ln}, column {header[c]!r}: not a number: {cell!r}") from None
            if not np.isfinite(data[r, c]):
                raise InputError(f"{path}: line {ln}, column {header[c]!r}: non-finite value {cell!r}")
    idx = {c: k for k, c in enumerate(header)}
    q = data[:, [idx[j] for j in joints]]
    qd = data[:, [idx[j + VEL_SUFFIX] for j in joints]] if vel else None
    return joint_log(data[:, 0], np.array(joints, dtype=str), q, qd, {}, str(path))


def save_joint_csv(path: Path, log: JointLog, overwrite: bool = False) -> Path:
    """Write a joint log as CSV (the format :func:`load_joint_csv` reads; no ground truth)."""
    bad = [nm for nm in log.joint_names if nm != nm.strip() or nm.endswith(VEL_SUFFIX) or nm == "t" or nm.startswith("#")]
    if bad:
        raise InputError(f"{path}: joint name(s) {bad} cannot be written as CSV columns")

    def write(f):
        import io as _io

        s = _io.StringIO()
        w = csv.writer(s, lineterminator="\n")
        head = ["t", *log.joint_names]
        if log.qd is not None:
            head += [nm + VEL_SUFFIX for nm in log.joint_names]
        w.writerow(head)
        data = log.t[:, None]
        data = np.hstack([data, log.q] + ([log.qd] if log.qd is not None else []))
        for row in data:
            w.writerow([repr(float(x)) for x in row])
        f.write(s.getvalue().encode("utf-8"))

    return atomic_write(path, overwrite, write)
