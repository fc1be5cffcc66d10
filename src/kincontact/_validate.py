"""Validation helpers used at the public boundary (messages say what was received)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .errors import InputError

ROT_TOL = 1e-6


def as_array(x, name: str, shape: Sequence[int | None] | None = None, *, finite: bool = True) -> np.ndarray:
    """Return ``x`` as a float64 array, checking its shape (``None`` = any size) and finiteness."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a numeric array, got {type(x).__name__} ({exc})") from None
    if shape is not None:
        ok = a.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, a.shape))
        if not ok:
            want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            raise InputError(f"{name}: expected shape {want}, got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))
        raise InputError(f"{name}: contains {len(bad)} non-finite value(s), first at index {tuple(int(i) for i in bad[0])}")
    return a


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


def positive(value, name: str) -> float:
    """Return ``value`` as a float, raising unless it is finite and > 0."""
    if isinstance(value, (str, bytes, bool)):
        raise InputError(f"{name}: expected a positive number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise InputError(f"{name}: expected a positive number, got {value!r}")
    return v
