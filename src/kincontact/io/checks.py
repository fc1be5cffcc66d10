"""Validation shared by the log readers: names, time stamps, ground-truth arrays, twist covariances and
the plausibility of values in SI units (``docs/formats.md``)."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .._validate import (
    MAX_JOINT_ANGLE,
    MAX_JOINT_VELOCITY,
    MAX_TIP_ANGULAR_SPEED,
    MAX_TIP_POSITION,
    MAX_TIP_SIZE,
    MAX_TIP_SPEED,
    MAX_TIP_SPREAD,
    as_array,
    check_magnitude,
    check_sample_intervals,
    check_time,
    implausible,
)
from ..errors import InputError
from ..logs import FingertipLog, JointLog
from .files import prefixed

__all__ = [
    "TRUTH_PREFIX",
    "check_tip_sizes",
    "check_twist_cov",
    "joint_log",
    "names_array",
    "plausible_fingertip_log",
    "plausible_joint_log",
    "split_truth",
    "truth_arrays",
]

#: Prefix of ground-truth arrays in log files; stripped in ``log.truth`` (file ``true_x`` ↔ ``truth["x"]``).
TRUTH_PREFIX = "true_"


def names_array(a: np.ndarray, name: str, n: int | None = None) -> tuple[str, ...]:
    a = np.asarray(a)
    if a.dtype.kind == "S":
        try:
            a = np.char.decode(a, "utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"{name}: names are not valid UTF-8 ({exc.reason} at byte {exc.start})") from None
    if a.dtype.kind != "U":
        raise InputError(f"{name}: expected an array of strings, got dtype {a.dtype}")
    if a.ndim != 1:
        raise InputError(f"{name}: expected shape (n,), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise InputError(f"{name}: expected {n} names, got {a.shape[0]}")
    names = tuple(str(x) for x in a)
    bad = [s for s in names if not s.isprintable()]
    if bad:
        raise InputError(f"{name}: names must be printable text, got {bad[0]!r}")
    if any(not s.strip() for s in names):
        raise InputError(f"{name}: names must be non-empty")
    dup = sorted({s for s in names if names.count(s) > 1})
    if dup:
        raise InputError(f"{name}: names must be unique, repeated: {dup}")
    return names


def split_truth(arrays: Mapping[str, np.ndarray], known: tuple[str, ...], where: str, what: str) -> dict:
    truth = {}
    for k, v in arrays.items():
        if k in known:
            continue
        if k.startswith(TRUTH_PREFIX) and len(k) > len(TRUTH_PREFIX):
            truth[k[len(TRUTH_PREFIX):]] = v
        else:
            raise InputError(
                f"{where}: unknown array {k!r} in a {what} (expected {', '.join(known)} or ground truth named {TRUTH_PREFIX}*)"
            )
    return truth


def truth_arrays(truth: Mapping) -> dict[str, np.ndarray]:
    return {TRUTH_PREFIX + str(k): np.asarray(v) for k, v in (truth or {}).items() if v is not None}


def check_twist_cov(c, m: int, n: int) -> np.ndarray:
    c = as_array(c, "twist_cov")
    if c.shape not in ((m, n, 6, 6), (n, 6, 6), (6, 6)):
        raise InputError(f"twist_cov: expected shape ({m}, {n}, 6, 6), ({n}, 6, 6) or (6, 6), got {c.shape}")
    asym = np.abs(c - np.swapaxes(c, -1, -2)).max(axis=(-2, -1))
    scale = np.abs(c).max(axis=(-2, -1)) + np.finfo(float).tiny
    if np.any(asym > 1e-9 * scale):
        idx = tuple(int(i) for i in np.argwhere(asym > 1e-9 * scale)[0])
        raise InputError(f"twist_cov: matrix at index {idx} is not symmetric")
    ev = np.linalg.eigvalsh(0.5 * (c + np.swapaxes(c, -1, -2)))
    bad = ev.min(axis=-1) < -1e-9 * scale
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(f"twist_cov: matrix at index {idx} is not positive semidefinite (eigenvalue {ev[idx].min():.3g})")
    return np.ascontiguousarray(np.broadcast_to(c, (m, n, 6, 6)))


_DEGREES = ((np.pi / 180.0, "degrees"),)


def plausible_fingertip_log(log: FingertipLog) -> FingertipLog:
    """Plausibility of a fingertip log read from a file (SI units): sample intervals, positions, speeds."""
    check_sample_intervals(log.t)
    check_magnitude(log.tip_pos, "tip_pos", MAX_TIP_POSITION, "m", ((1e-3, "millimetres"),))
    if log.n > 1:  # the fingertips of one hand lie within a hand's span of each other
        spread = np.linalg.norm(log.tip_pos[:, :, None] - log.tip_pos[:, None, :], axis=-1)
        check_magnitude(spread, "tip_pos (distance between fingertips)", MAX_TIP_SPREAD, "m", ((1e-3, "millimetres"),))
    check_magnitude(log.tip_lin_vel, "tip_lin_vel", MAX_TIP_SPEED, "m/s", ((1e-3, "millimetres per second"),))
    check_magnitude(log.tip_ang_vel, "tip_ang_vel", MAX_TIP_ANGULAR_SPEED, "rad/s", ((np.pi / 180.0, "degrees per second"),))
    return log


def plausible_joint_log(log: JointLog) -> JointLog:
    """Plausibility of a joint log read from a file (SI units): sample intervals, angles, velocities."""
    check_sample_intervals(log.t)
    check_magnitude(log.q, "q", MAX_JOINT_ANGLE, "rad", _DEGREES)
    if log.qd is not None:
        check_magnitude(log.qd, "qd", MAX_JOINT_VELOCITY, "rad/s", ((np.pi / 180.0, "degrees per second"),))
    return log


def check_tip_sizes(names, surfaces, where: str) -> None:
    """Plausibility of fingertip surfaces (m): a size above :data:`MAX_TIP_SIZE` is likely millimetres."""
    for name, surf in zip(names, surfaces):
        if surf.size > MAX_TIP_SIZE:
            hint = " (looks like millimetres)" if surf.size * 1e-3 <= MAX_TIP_SIZE else ""
            implausible(
                f"{where}: finger {name!r}: a {type(surf).__name__.lower()} of size "
                f"{surf.size:g} m is larger than a fingertip ({MAX_TIP_SIZE:g} m){hint}"
            )


def joint_log(t, names, q, qd, truth, where: str) -> JointLog:
    try:
        q = as_array(q, "q", (None, None))
        m = q.shape[0]
        if m == 0:
            raise InputError("q: the log has no samples (m = 0)")
        t = check_time(as_array(t, "t", (m,)))
        names = names_array(np.asarray(names), "joint_names", q.shape[1])
        if q.shape[1] == 0:
            raise InputError("q: the log has no joints (nq = 0)")
        if qd is not None:
            qd = as_array(qd, "qd", q.shape)
        return plausible_joint_log(JointLog(t, names, q, qd, dict(truth)))
    except InputError as exc:
        raise prefixed(where, exc) from None
