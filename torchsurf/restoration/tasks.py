"""Hole filling and context-aware completion (spec §3): pre-processing, masks, then the ADMM."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..structures.meshes import Meshes
from .completion import Completion, merge_patch
from .holes import HoleFilling, close_holes, damaged_edges
from .params import RestorationParams
from .pipeline import RestorationResult, restore

STRIP_MASKS = ("adaptive", "smooth", "sharp")


@dataclass(frozen=True)
class FilledHoles:
    """Output of :func:`fill_holes`: the pre-processing (``filling``) and the ADMM run (``result``;
    ``result.meshes`` is the repaired mesh)."""

    filling: HoleFilling
    result: RestorationResult


@dataclass(frozen=True)
class Completed:
    """Output of :func:`complete`: the merge (``merge``) and the ADMM run (``result``)."""

    merge: Completion
    result: RestorationResult


def fill_holes(mesh: Meshes, params: RestorationParams | str = "fill-holes", *, loops: Sequence[int] | None = None,
               keep_longest_open: bool = False, free_rim: bool = False, **kwargs) -> FilledHoles:
    """Close the boundary loops of one mesh with faired patches, then restore (spec §3).

    ``M_V = 0`` on the patch vertices (and on the loops' rim with ``free_rim``); ``M_E = 0`` is
    forced on every edge touching the damaged region ``S_D`` (patch plus rim), so only the
    Willmore term shapes the fill while the rest of the mesh is denoised.

    Args:
        mesh: a batch of one manifold, consistently oriented mesh.
        params: :class:`RestorationParams`, preset name or YAML path.
        loops, keep_longest_open: which boundary loops to fill (see :func:`close_holes`).
        kwargs: passed to :func:`restore` (``progress``, ``callbacks``, ``time_budget``).
    """
    filling = close_holes(mesh, loops, keep_longest_open=keep_longest_open)
    filled = filling.meshes
    free = filling.damaged_vertices if free_rim else filling.patch_vertices
    lock = torch.where(damaged_edges(filled, filling.damaged_vertices), 0, -1)
    result = restore(filled, params, vertex_mask=(~free).to(filled.dtype), edge_lock=lock, **kwargs)
    return FilledHoles(filling, result)


def complete(mesh: Meshes, patch: Meshes, params: RestorationParams | str = "complete", *,
             region_faces: torch.Tensor | None = None, loop: int | None = None, strip: str = "adaptive",
             strip_rings: int = 2, **kwargs) -> Completed:
    """Replace a region (or fill a hole) of ``mesh`` with an aligned template ``patch``, then
    restore with the strip mask of spec §3.

    ``M_V = 0`` on ``strip(b_0)`` and 1 elsewhere, including the template (anchored to its
    initial positions). ``strip`` picks ``M_E`` on the strip's edges: ``"adaptive"`` (the
    sharp-edge test on the merged initial mesh, which keeps creases continuous across the
    seam), ``"smooth"`` (all 0) or ``"sharp"`` (all 1).

    Args:
        region_faces: (F,) bool faces to replace, or ``None`` if the region is a hole (``loop``).
        kwargs: passed to :func:`restore`.
    """
    if strip not in STRIP_MASKS:
        raise InputError(f"strip must be one of {STRIP_MASKS}, got {strip!r}")
    merge = merge_patch(mesh, region_faces, patch, loop=loop, strip_rings=strip_rings)
    merged = merge.meshes
    lock = torch.full((merged.topology.n_edges,), -1, dtype=torch.long, device=merged.device)
    if strip != "adaptive":
        lock[merge.strip_edges] = 1 if strip == "sharp" else 0
    result = restore(merged, params, target=merge.fidelity_target,
                     vertex_mask=(~merge.strip_vertices).to(merged.dtype), edge_lock=lock, **kwargs)
    return Completed(merge, result)
