"""Error landscape (paper fig. 7): the inconsistency ``L`` on a 2-D grid of contact estimates.

The paper's reduction: longitudes at their (true or estimated) values, the colatitude of finger 0 on one
axis and a common colatitude of all other fingers on the other. Any pair of chart parameters can be
chosen instead. Angles in radians; see ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import as_array, positive
from .errors import InputError
from .identify import normal_terms, prepare
from .logs import FingertipLog
from .measure import SHIFT_RTOL, Problem
from .scene import Scene
from .surfaces import direction_from_params

try:  # numba is a core dependency; without it the numpy reference serves (measure.evaluate)
    from .kernels import backend
    from .kernels_identify import grid_cost_kernel
except ModuleNotFoundError as _exc:  # pragma: no cover - exercised only on installs without numba
    if _exc.name not in ("numba", "llvmlite"):
        raise
    backend = grid_cost_kernel = None  # pyright: ignore[reportConstantRedefinition]

__all__ = ["Landscape", "landscape", "MAX_RESOLUTION"]

#: Largest grid resolution (points per axis) :func:`landscape` accepts.
MAX_RESOLUTION = 1000
#: Grid points x samples x fingers evaluated at once (bounds the memory to a few hundred MB).
_WORK_PER_CHUNK = 400_000


@dataclass(frozen=True)
class Landscape:
    """``L (ny, nx)`` on the grid ``x (nx,)``, ``y (ny,)`` (rad) around ``center (n, 2)`` (rad)."""

    x: np.ndarray
    y: np.ndarray
    L: np.ndarray
    center: np.ndarray
    x_label: str
    y_label: str
    marker: tuple[float, float] = (np.nan, np.nan)
    """The grid coordinates (rad) of ``center``."""

    @property
    def argmin(self) -> tuple[float, float]:
        """Grid point ``(x, y)`` of the smallest ``L``."""
        j, i = np.unravel_index(np.argmin(self.L), self.L.shape)
        return float(self.x[i]), float(self.y[j])


def landscape(
    log: FingertipLog,
    scene: Scene,
    center: np.ndarray,
    x_params=((0, 1),),
    y_params=None,
    span: float = np.deg2rad(30.0),
    resolution: int = 121,
    chunk: int | None = None,
) -> Landscape:
    """Evaluate ``L`` (eq. 8 summed over the log's samples) on a grid around ``center (n, 2)``.

    ``x_params`` / ``y_params``: the chart parameters ``(finger, 0 | 1)`` set to the x / y grid value
    (several tied together = the same value); the default y is the colatitude of all fingers but the
    first (the paper's fig. 7). The grid spans ``center ± span`` (rad) with ``resolution`` points per axis
    (2 to :data:`MAX_RESOLUTION`); ``chunk`` grid points are evaluated at once (default: as many as keep
    the memory to a few hundred MB).
    """
    if not isinstance(log, FingertipLog) or not isinstance(scene, Scene):
        raise InputError(f"landscape: expected a FingertipLog and a Scene, got {type(log).__name__} and {type(scene).__name__}")
    center = as_array(center, "landscape center", (scene.n, 2))
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or not 2 <= resolution <= MAX_RESOLUTION:
        raise InputError(f"landscape resolution: expected an integer from 2 to {MAX_RESOLUTION}, got {resolution!r}")
    span = positive(span, "landscape span")
    if chunk is None:
        chunk = max(1, _WORK_PER_CHUNK // (log.m * scene.n))
    elif isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise InputError(f"landscape chunk: expected an integer >= 1, got {chunk!r}")
    if y_params is None:
        y_params = tuple((i, 1) for i in range(1, scene.n))
    try:
        x_params, y_params = tuple(tuple(p) for p in x_params), tuple(tuple(p) for p in y_params)
        ok = bool(x_params) and bool(y_params) and all(len(p) == 2 and 0 <= p[0] < scene.n and p[1] in (0, 1) for p in x_params + y_params)
    except TypeError:
        ok = False
    if not ok:
        raise InputError(f"landscape x_params / y_params: expected pairs (finger 0..{scene.n - 1}, 0 | 1), got {x_params!r} / {y_params!r}")
    x0 = center[x_params[0]]
    y0 = center[y_params[0]]
    xs = x0 + np.linspace(-span, span, resolution)
    ys = y0 + np.linspace(-span, span, resolution)
    X, Y = np.meshgrid(xs, ys)
    U = np.broadcast_to(center, X.shape + center.shape).copy()
    for f, k in x_params:
        U[..., f, k] = X + (center[f, k] - x0)
    for f, k in y_params:
        U[..., f, k] = Y + (center[f, k] - y0)
    pb = Problem.from_log(log, scene)
    prep = prepare(pb) if prepare is not None else None  # the contact-independent products, once
    out = np.empty(X.size)
    if prep is not None and grid_cost_kernel is not None and backend is not None and backend() == "numba" and not prep.given:
        # each finger's directions: one per grid column (x only), row (y only), point (both) or one (neither);
        # the kernel computes a finger's terms once per direction and sums them per point
        atoms, owner, point_atoms, off = [], [], np.empty((X.size, scene.n), dtype=np.int64), 0
        for f in range(scene.n):
            on_x, on_y = any(p[0] == f for p in x_params), any(p[0] == f for p in y_params)
            if on_x and on_y:
                a, idx = U[:, :, f].reshape(-1, 2), np.arange(X.size)
            elif on_x:
                a, idx = U[0, :, f], np.tile(np.arange(resolution), resolution)
            elif on_y:
                a, idx = U[:, 0, f], np.repeat(np.arange(resolution), resolution)
            else:
                a, idx = U[0, 0, f][None], np.zeros(X.size, dtype=np.int64)
            atoms.append(a)
            owner.append(np.full(len(a), f, dtype=np.int64))
            point_atoms[:, f] = idx + off
            off += len(a)
        atom_s = np.ascontiguousarray(direction_from_params(np.concatenate(atoms)))
        own = np.concatenate(owner)
        for a in range(0, X.size, chunk):
            out[a : a + chunk] = grid_cost_kernel(*prep.args(), atom_s, own, np.ascontiguousarray(point_atoms[a : a + chunk]), SHIFT_RTOL)  # pyright: ignore[reportCallIssue]
    else:
        s = direction_from_params(U.reshape(-1, scene.n, 2))
        for a in range(0, len(s), chunk):
            out[a : a + chunk] = normal_terms(pb, s[a : a + chunk], False, prep)[0]
    names = scene.finger_names

    def label(ps):
        return " = ".join(f"{'lon' if k == 0 else 'colat'}({names[f]})" for f, k in ps) + " [deg]"

    return Landscape(xs, ys, out.reshape(X.shape), center, label(x_params), label(y_params), (float(x0), float(y0)))
