"""Plots (PNG files) of landscapes, observer runs and validation errors. Uses matplotlib's Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError

__all__ = ["run_landscape", "plot_landscape", "plot_series", "check_writable", "IMAGE_SUFFIXES"]

#: File name endings the plots are written in (the format follows the ending; nothing is appended).
IMAGE_SUFFIXES = (".png", ".pdf", ".svg")


def check_writable(path, overwrite: bool, suffixes: tuple[str, ...] | None = None) -> Path:
    """The output path, refusing to replace an existing file unless ``overwrite`` and, with
    ``suffixes``, a name without one of them (for plots :data:`IMAGE_SUFFIXES`: matplotlib would append
    ``.png`` to a bare name and write another file than the one checked); creates parent folders."""
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(f"{p}: expected a file name ending in {', '.join(suffixes)}")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, expected a file path")
    if (p.exists() or p.is_symlink()) and not overwrite:
        raise InputError(f"{p} exists; pass overwrite=True (--overwrite) to replace it")
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def _save(fig, p: Path, dpi: int = 110) -> None:
    """Write ``fig`` to ``p`` through a temporary file in the same folder (an error leaves no partial file);
    ``p`` was checked by :func:`check_writable`."""
    from ..io.files import atomic_write

    atomic_write(p, True, lambda f: fig.savefig(f, dpi=dpi, format=p.suffix[1:].lower()))


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_landscape(landscapes: Sequence, out_png, titles: Sequence[str] | None = None, overwrite=False) -> Path:
    """Density plots of ``log10 L`` (one panel per landscape), the centre marked (red +); returns the path."""
    p = check_writable(out_png, overwrite, IMAGE_SUFFIXES)
    plt = _plt()
    k = len(landscapes)
    fig, axes = plt.subplots(1, k, figsize=(4.2 * k, 3.8), squeeze=False)
    for a, ls in enumerate(landscapes):
        ax = axes[0, a]
        Z = np.log10(np.maximum(ls.L, 1e-300))
        finite = Z[np.isfinite(Z)]
        lo = np.percentile(finite, 1) if finite.size else 0
        im = ax.pcolormesh(np.rad2deg(ls.x), np.rad2deg(ls.y), Z, shading="auto", cmap="viridis", vmin=lo)
        fig.colorbar(im, ax=ax, label="log10 L")
        ax.plot(np.rad2deg(ls.marker[0]), np.rad2deg(ls.marker[1]), "r+", ms=12, mew=2)
        ax.set_xlabel(ls.x_label)
        ax.set_ylabel(ls.y_label)
        if titles:
            ax.set_title(titles[a])
    fig.tight_layout()
    _save(fig, p)
    plt.close(fig)
    return p


def plot_series(t, series: dict, out_png, ylabel: str, title: str = "", overwrite=False, styles=None) -> Path:
    """Line plot of named series over time ``t`` (s); each value is ``(m,)`` or ``(m, k)``."""
    if not series:
        raise InputError("plot_series: nothing to plot")
    p = check_writable(out_png, overwrite, IMAGE_SUFFIXES)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    for name, y in series.items():
        st = (styles or {}).get(name, {})
        ax.plot(t, y, label=name, **st)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    _save(fig, p)
    plt.close(fig)
    return p


def run_landscape(log, scene, out_png, center=None, span=np.deg2rad(30.0), resolution=121, overwrite=False) -> str:
    """Compute the landscape (centred on ``center`` or on the identified contacts) and write a PNG."""
    from ..identify import identify
    from ..landscape import landscape

    if center is None:
        center = identify(log, scene).u
    ls = landscape(log, scene, center, span=span, resolution=resolution)
    plot_landscape([ls], out_png, titles=[f"{log.m} sample(s)"], overwrite=overwrite)
    xm, ym = ls.argmin
    return (
        f"landscape {resolution}x{resolution} around the estimate written to {out_png}; "
        f"grid minimum at {np.rad2deg(xm):.2f} deg / {np.rad2deg(ym):.2f} deg; "
        f"L from {ls.L.min():.3e} to {ls.L.max():.3e}"
    )
