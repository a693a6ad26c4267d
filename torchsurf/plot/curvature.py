"""Side-by-side renders of meshes coloured by signed mean curvature (before / after figures)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import torch

from ..ops import mean_curvature
from ..structures.meshes import Meshes
from .render import render_meshes


def render_mean_curvature(meshes: Sequence[Meshes], path: str | os.PathLike, titles: Sequence[str], *,
                          view: tuple[float, float] = (25.0, -60.0), overwrite: bool = False) -> Path:
    """One panel per single-mesh batch, coloured by :func:`~torchsurf.ops.mean_curvature` on one
    symmetric range: the 99th percentile of ``|H|`` on the last mesh (the result), so a noisy
    input saturates instead of washing out the result."""
    curvatures = [mean_curvature(m) for m in meshes]
    finite = curvatures[-1][torch.isfinite(curvatures[-1])].abs()
    limit = float(torch.quantile(finite, 0.99)) if finite.numel() else 0.0
    return render_meshes([(m.verts_packed(), m.faces_packed(), h) for m, h in zip(meshes, curvatures)], path,
                         titles=titles, cmap="coolwarm", vmin=-limit if limit else None, vmax=limit or None,
                         view=view, colorbar_label="mean curvature", overwrite=overwrite)
