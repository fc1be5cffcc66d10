"""Validation helpers used at the public boundary (messages say what was received).

Three kinds of checks:

* **well-formed** (:func:`as_array`, :func:`check_rotations`, :func:`positive`, :func:`check_options`):
  types, shapes, finiteness, ranges that no input can violate and still mean something;
* **representable** (:data:`MAX_MAGNITUDE`): values so large or small that the estimators' products
  overflow in floating point are refused always;
* **plausible** (:func:`implausible` with the ranges below): values that are valid numbers but almost
  certainly a slip of units (degrees for radians, milliseconds for seconds, millimetres for metres).
  These raise :class:`InputError` naming the likely slip; a user whose data really are like that turns
  the checks off with ``with plausibility_checks(False): ...`` (``--no-plausibility-check`` on the
  command line). One switch for all of them.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
from typing import Iterator, Sequence

import numpy as np

from .errors import InputError

ROT_TOL = 1e-6

#: Largest magnitude of any input value in SI units: beyond it the estimators' squares and products
#: of values and inverse covariances overflow (always refused, whatever the plausibility switch).
MAX_MAGNITUDE = 1e30

# ---- plausible ranges (SI units); docs/formats.md states them ------------------------------------
#: median sample interval (s): 0.1 ms (10 kHz) to 1 s (1 Hz)
SAMPLE_INTERVAL_RANGE = (1e-4, 1.0)
#: largest plausible |joint angle| (rad) of a revolute finger joint; a degree value exceeds it
MAX_JOINT_ANGLE = 2.0 * np.pi
#: how far (rad) a joint angle may lie outside the model's limits before it is called implausible
JOINT_LIMIT_MARGIN = 0.5
#: largest plausible |joint velocity| (rad/s)
MAX_JOINT_VELOCITY = 100.0
#: largest plausible fingertip surface size (m): a radius of 0.1 m is a hand-sized ball, not a tip
MAX_TIP_SIZE = 0.1
#: largest plausible |fingertip position| (m) from the world origin, distance between two fingertips
#: of one hand at one sample (m), and fingertip speeds
MAX_TIP_POSITION = 1e4
MAX_TIP_SPREAD = 1.0
MAX_TIP_SPEED = 10.0  # m/s
MAX_TIP_ANGULAR_SPEED = 100.0  # rad/s

_PLAUSIBILITY = contextvars.ContextVar("kincontact_plausibility_checks", default=True)
PLAUSIBILITY_HINT = "if the values are right, pass --no-plausibility-check (Python: with kincontact.io.plausibility_checks(False))"


@contextlib.contextmanager
def plausibility_checks(enabled: bool) -> Iterator[None]:
    """Context manager: turn the plausibility checks (units slips) on or off inside the block.

    The well-formedness checks (shapes, finiteness, magnitudes that overflow) stay on.
    """
    token = _PLAUSIBILITY.set(bool(enabled))
    try:
        yield
    finally:
        _PLAUSIBILITY.reset(token)


def plausibility_enabled() -> bool:
    """Whether the plausibility checks are on (the default) in the current context."""
    return _PLAUSIBILITY.get()


def implausible(message: str) -> None:
    """Raise :class:`InputError` with ``message`` and the hint how to go on, unless checks are off."""
    if _PLAUSIBILITY.get():
        raise InputError(f"{message}; {PLAUSIBILITY_HINT}")


def _units_hint(value: float, lo: float, hi: float, units: Sequence[tuple[float, str]]) -> str:
    """'looks like <unit>' for the first factor that brings ``value`` into ``[lo, hi]``, else ''."""
    for factor, name in units:
        if lo <= value * factor <= hi:
            return f" (looks like {name})"
    return ""


def check_sample_intervals(t: np.ndarray, name: str = "t") -> None:
    """Plausibility of the median sample interval of stamps ``t`` (s): within :data:`SAMPLE_INTERVAL_RANGE`."""
    if t.shape[0] < 2:
        return
    dt = float(np.median(np.diff(t)))
    lo, hi = SAMPLE_INTERVAL_RANGE
    if not lo <= dt <= hi:
        hint = _units_hint(dt, lo, hi, ((1e-3, "milliseconds"), (1e-6, "microseconds"), (1e-9, "nanoseconds")))
        implausible(f"{name}: median sample interval {dt:.3g} s is outside {lo:g} s to {hi:g} s{hint}; time stamps are in seconds")


def check_magnitude(a: np.ndarray, name: str, limit: float, unit: str, units: Sequence[tuple[float, str]] = ()) -> None:
    """Plausibility: ``max |a| <= limit``; the message names a units slip that would explain it."""
    if a.size == 0:
        return
    big = float(np.max(np.abs(a)))
    if big > limit:
        hint = _units_hint(big, 0.0, limit, units)
        implausible(f"{name}: |value| up to {big:.4g} {unit} exceeds the plausible {limit:g} {unit}{hint}")


_KIND_NAMES = {"c": "complex", "M": "datetime", "m": "timedelta", "U": "string", "S": "bytes string", "V": "structured", "O": "object"}


def as_array(x, name: str, shape: Sequence[int | None] | None = None, *, finite: bool = True) -> np.ndarray:
    """Return ``x`` as a float64 array, checking its dtype (real numbers or booleans), its shape
    (``None`` = any size), finiteness and magnitude (:data:`MAX_MAGNITUDE`)."""
    try:
        raw = np.asarray(x)
    except Exception as exc:  # ragged nested sequences, objects whose __array__ fails
        raise InputError(f"{name}: expected a numeric array, got {type(x).__name__} ({exc})") from None
    kind = raw.dtype.kind
    if kind in "cMmUSV":
        what = _KIND_NAMES[kind]
        hint = {
            "c": "; complex values have no meaning here (take .real only if the imaginary part is noise)",
            "M": "; give time stamps as float seconds, e.g. (t - t[0]) / np.timedelta64(1, 's')",
            "m": "; give durations as float seconds",
            "U": "; numbers are expected (parse the text first)",
            "S": "; numbers are expected (parse the text first)",
        }.get(kind, "")
        raise InputError(f"{name}: expected a numeric array of real numbers, got a {what} array (dtype {raw.dtype}){hint}")
    try:
        a = np.asarray(raw, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"{name}: expected a numeric array, got {type(x).__name__} ({exc})") from None
    if shape is not None:
        ok = a.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, a.shape))
        if not ok:
            want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            raise InputError(f"{name}: expected shape {want}, got {a.shape}")
    if finite:
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))
            raise InputError(f"{name}: contains {len(bad)} non-finite value(s), first at index {tuple(int(i) for i in bad[0])}")
        if a.size and float(np.max(np.abs(a))) > MAX_MAGNITUDE:
            raise InputError(
                f"{name}: |value| up to {float(np.max(np.abs(a))):.3g} exceeds "
                f"{MAX_MAGNITUDE:g} (SI units); such values overflow the estimators"
            )
    return a


def check_time(t, name: str = "t") -> np.ndarray:
    """``t`` as a float array ``(m,)`` of time stamps (s): at least one sample, strictly increasing."""
    t = as_array(t, name, (None,))
    if t.shape[0] == 0:
        raise InputError(f"{name}: the log has no samples (m = 0)")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0))
        raise InputError(
            f"{name}: time stamps must be strictly increasing, but {name}[{i + 1}] = {float(t[i + 1])!r} <= {name}[{i}] = {float(t[i])!r}"
        )
    return t


def finger_indices(fingers, names: tuple[str, ...]) -> list[int]:
    """Indices into ``names`` of fingers given by name or (possibly negative) index; InputError for unknown ones."""
    if isinstance(fingers, (str, bytes)) or not hasattr(fingers, "__iter__"):
        raise InputError(f"fingers: expected a sequence of finger names or indices, got {fingers!r}")
    out = []
    for f in fingers:
        if isinstance(f, str):
            if f not in names:
                raise InputError(f"unknown finger {f!r} (known: {', '.join(names)})")
            out.append(names.index(f))
        else:
            if isinstance(f, bool) or not isinstance(f, (int, np.integer)):
                raise InputError(f"finger {f!r}: expected a finger name or an integer index")
            i = int(f)
            if not -len(names) <= i < len(names):
                raise InputError(f"finger index {i} out of range for {len(names)} fingers")
            out.append(i % len(names))
    return out


def check_rotations(R: np.ndarray, name: str, tol: float = ROT_TOL) -> None:
    """Raise if any (..., 3, 3) matrix is not a proper rotation to ``tol``."""
    err = np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max(axis=(-2, -1))
    det = np.linalg.det(R)
    bad = (err > tol) | (det < 0.0)
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(
            f"{name}: matrix at index {idx} is not a rotation (|R^T R - I| = {err[idx]:.2e}, det = {det[idx]:.3f}; tolerance {tol:g})"
        )


def _number(value, name: str, what: str) -> float:
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise InputError(f"{name}: expected {what}, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name}: expected {what}, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{name}: expected {what}, got {value!r}")
    return v


def positive(value, name: str) -> float:
    """Return ``value`` as a float, raising unless it is finite and > 0."""
    v = _number(value, name, "a positive number")
    if v <= 0.0:
        raise InputError(f"{name}: expected a positive number, got {value!r}")
    return v


def check_options(
    opts,
    *,
    nonnegative: Sequence[str] = (),
    real: Sequence[str] = (),
    probability: Sequence[str] = (),
    from_zero: Sequence[str] = (),
) -> None:
    """Validate the fields of an option dataclass ``opts`` by their annotated types (for ``__post_init__``).

    ``bool`` fields must be booleans; ``int`` fields integers >= 1 (>= 0 if named in ``from_zero``);
    ``float`` fields finite numbers > 0, or >= 0 if named in ``nonnegative``, any finite number if in
    ``real``, strictly between 0 and 1 if in ``probability``; ``... | None`` fields also accept ``None``.
    Raises :class:`InputError` naming the class and the field.
    """
    cls = type(opts).__name__
    for f in dataclasses.fields(opts):
        value = getattr(opts, f.name)
        ann = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        optional = "None" in ann
        base = ann.replace("| None", "").replace("None |", "").strip()
        where = f"{cls}.{f.name}"
        if optional and value is None:
            continue
        if base == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise InputError(f"{where}: expected True or False, got {value!r}")
        elif base == "int":
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise InputError(f"{where}: expected an integer, got {value!r}")
            low = 0 if f.name in from_zero else 1
            if value < low:
                raise InputError(f"{where}: expected an integer >= {low}, got {value!r}")
        elif base == "float":
            if f.name in real:
                _number(value, where, "a finite number")
            elif f.name in nonnegative:
                if _number(value, where, "a number >= 0") < 0:
                    raise InputError(f"{where}: expected a number >= 0, got {value!r}")
            elif f.name in probability:
                if not 0.0 < _number(value, where, "a probability in (0, 1)") < 1.0:
                    raise InputError(f"{where}: expected a probability in (0, 1), got {value!r}")
            else:
                positive(value, where)


def check_log_and_scene(log, scene, where: str) -> None:
    """Raise :class:`InputError` unless ``log`` is a :class:`~kincontact.logs.FingertipLog` and
    ``scene`` a :class:`~kincontact.scene.Scene` with as many fingers (for the estimators' entry points)."""
    from .logs import FingertipLog
    from .scene import Scene

    if not isinstance(log, FingertipLog) or not isinstance(scene, Scene):
        raise InputError(f"{where}: expected a FingertipLog and a Scene, got {type(log).__name__} and {type(scene).__name__}")
    if log.n != scene.n:
        raise InputError(f"{where}: finger count mismatch: the log has {log.n} fingers, the scene {scene.n}")


def check_instance(value, cls: type, name: str):
    """``value`` if it is a ``cls`` (e.g. an options dataclass), else :class:`InputError` naming ``name``."""
    if not isinstance(value, cls):
        raise InputError(f"{name}: expected a {cls.__name__}, got {type(value).__name__}")
    return value
