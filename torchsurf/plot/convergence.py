"""Convergence plots of a :class:`torchsurf.loop.History`: energies and residuals per item."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal, Optional, Sequence, Tuple, Union

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..atomic import atomic_path
from ..errors import InputError
from ..loop import History, RunResult

MAX_LEGEND_ITEMS = 10


def _as_numpy(x) -> Optional[np.ndarray]:
    if x is None:
        return None
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _figure(size: Tuple[int, int], dpi: int) -> Figure:
    """A pyplot-free Agg figure of exactly ``size`` pixels (never opens a window)."""
    if (len(size) != 2 or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 16
                              for s in size)):
        raise InputError(f"size must be (width, height) in pixels, each an int >= 16, got {size!r}")
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or dpi < 10:
        raise InputError(f"dpi must be an int >= 10, got {dpi!r}")
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Union[str, os.PathLike], overwrite: bool, dpi: int) -> Path:
    if Path(path).suffix.lower() != ".png":
        raise InputError(f"output path {path} must end in .png")
    with atomic_path(path, overwrite=overwrite) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path).expanduser().resolve()


def plot_convergence(history: Union[History, RunResult], path: Union[str, os.PathLike], *,
                     items: Optional[Sequence[int]] = None, tol: Optional[float] = None,
                     energy: Literal["value", "gap"] = "value", energy_log: bool = False,
                     title: Optional[str] = None,
                     size: Tuple[int, int] = (1000, 420), dpi: int = 100,
                     overwrite: bool = False) -> Path:
    """Plot energies and residuals (log scale) per item against the iteration, to a PNG.

    Args:
        history: a :class:`~torchsurf.loop.History` (or a :class:`~torchsurf.loop.RunResult`)
            with ``residuals`` ``(iters, n_items)`` and optional ``energies`` ``(iters, n_items)``
            (NaN after an item converged: its curve ends there).
        path: output ``.png``; written atomically, never over an existing file unless
            ``overwrite``.
        items: item ids to draw (default all); a legend is drawn for up to 10 items.
        tol: draw the convergence tolerance as a dashed line on the residual panel.
        energy: ``"value"`` plots the energies; ``"gap"`` plots ``E_k - min_j E_j`` per item on
            a log scale (items of very different energy levels stay readable).
        energy_log: log scale for ``"value"`` energies (only if all drawn energies are > 0).
        title: figure title.
        size: ``(width, height)`` in pixels of the PNG.
        dpi: resolution used to map ``size`` to inches.
        overwrite: replace an existing file.

    Returns:
        The resolved output path.

    Raises:
        InputError: bad history, items, size or path.
    """
    if isinstance(history, RunResult):
        history = history.history
    if not hasattr(history, "residuals"):
        raise InputError(f"plot_convergence needs a History or RunResult, got {type(history).__name__}")
    res = _as_numpy(history.residuals)
    en = _as_numpy(getattr(history, "energies", None))
    e0 = _as_numpy(getattr(history, "initial_energies", None))
    if res.ndim != 2:
        raise InputError(f"history residuals must be (iters, n_items), got shape {res.shape}")
    n_items = res.shape[1]
    if en is not None and en.shape != res.shape:
        raise InputError(f"history energies have shape {en.shape}, residuals {res.shape}")
    if energy not in ("value", "gap"):
        raise InputError(f"energy must be 'value' or 'gap', got {energy!r}")
    sel = list(range(n_items)) if items is None else [int(i) for i in items]
    bad = [i for i in sel if not 0 <= i < n_items]
    if bad:
        raise InputError(f"items {bad} out of range [0, {n_items})")

    fig = _figure(size, dpi)
    panels = 2 if en is not None else 1
    axes = [fig.add_subplot(1, panels, p + 1) for p in range(panels)]
    ax_r = axes[-1]
    its = np.arange(1, res.shape[0] + 1)
    colors = _item_colors(len(sel))
    legend = len(sel) <= MAX_LEGEND_ITEMS
    for c, i in zip(colors, sel):
        label = f"item {i}" if legend else None
        r = res[:, i].copy()
        r[r <= 0] = np.nan                       # log axis: exact zeros are not drawable
        ax_r.plot(its, r, color=c, lw=1.4, label=label)
        if en is not None:
            x, y = its, en[:, i]
            if e0 is not None and e0.shape == (n_items,):
                x, y = np.concatenate([[0], its]), np.concatenate([[e0[i]], y])
            if energy == "gap":
                finite = y[np.isfinite(y)]
                y = y - finite.min() if finite.size else y
                y = np.where(y > 0, y, np.nan)
            axes[0].plot(x, y, color=c, lw=1.4, label=label)
    ax_r.set_yscale("log")
    ax_r.set_xlabel("iteration")
    ax_r.set_ylabel("residual")
    ax_r.set_title("residuals")
    if tol is not None and tol > 0:
        ax_r.axhline(tol, color="0.3", ls="--", lw=1.0, label="tol" if legend else None)
    if en is not None:
        ax_e = axes[0]
        drawn = en[:, sel]
        if energy == "gap" or (energy_log and np.all(drawn[np.isfinite(drawn)] > 0)):
            ax_e.set_yscale("log")
        ax_e.set_xlabel("iteration")
        ax_e.set_ylabel("energy - min energy" if energy == "gap" else "energy")
        ax_e.set_title("energy gaps" if energy == "gap" else "energies")
    for ax in axes:
        ax.grid(True, which="major", alpha=0.3)
        if res.shape[0] == 0:
            ax.text(0.5, 0.5, "no iterations", ha="center", va="center", transform=ax.transAxes)
    if legend and len(sel):
        ax_r.legend(fontsize="small", loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, overwrite, dpi)


def _item_colors(n: int):
    from matplotlib import colormaps

    if n <= 10:
        cmap = colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = colormaps["viridis"]
    return [cmap(t) for t in np.linspace(0, 1, n)]
