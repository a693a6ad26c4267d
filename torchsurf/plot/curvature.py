"""Side-by-side renders of meshes coloured by signed mean curvature (before / after figures)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import torch

from ..ops import mean_curvature, vertex_normals
from ..structures.meshes import Meshes
from .render import render_meshes

DEFAULT_VIEW = (25.0, -60.0)


def view_facing(mesh: Meshes, vertices: torch.Tensor) -> tuple[float, float]:
    """``(elev, azim)`` in degrees looking down the summed area-weighted normal of ``vertices``
    (a bool mask or ids of the one-mesh batch ``mesh``): a region seen face-on. A region whose
    normals cancel (or an empty one) gets the default view."""
    n = vertex_normals(mesh.verts_packed(), mesh.faces_packed())[vertices].sum(0)
    if not float(n.norm()) > 0:
        return DEFAULT_VIEW
    n = n / n.norm()
    return math.degrees(math.asin(float(n[2].clamp(-1, 1)))), math.degrees(math.atan2(float(n[1]), float(n[0])))


def render_mean_curvature(meshes: Sequence[Meshes], path: str | os.PathLike, titles: Sequence[str], *,
                          view: tuple[float, float] = DEFAULT_VIEW, overwrite: bool = False) -> Path:
    """One panel per single-mesh batch, coloured by :func:`~torchsurf.ops.mean_curvature` on one
    symmetric range: the 99th percentile of ``|H|`` on the last mesh (the result), so a noisy
    input saturates instead of washing out the result."""
    curvatures = [mean_curvature(m) for m in meshes]
    finite = curvatures[-1][torch.isfinite(curvatures[-1])].abs()
    limit = float(torch.quantile(finite, 0.99)) if finite.numel() else 0.0
    return render_meshes([(m.verts_packed(), m.faces_packed(), h) for m, h in zip(meshes, curvatures)], path,
                         titles=titles, cmap="coolwarm", vmin=-limit if limit else None, vmax=limit or None,
                         view=view, colorbar_label="mean curvature", overwrite=overwrite)
