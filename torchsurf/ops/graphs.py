"""Weighted edge graphs of mesh batches (the graphs of the p-Laplacian and of graph osmosis)."""

from __future__ import annotations

from ..errors import InputError
from ..structures.graphs import Graphs
from ..structures.meshes import Meshes, check_meshes
from .laplacian import halfedge_weights

MESH_WEIGHTS = ("uniform", "cotan", "scale_umbrella", "kernel")


def mesh_graph(meshes: Meshes, weights: str = "uniform", sigma: float | None = None) -> Graphs:
    """The edge graphs of a mesh batch (faces are only used to find the edges).

    Args:
        meshes: batch of B meshes.
        weights: ``"uniform"`` (``w = 1``), ``"cotan"`` (``(cot a + cot b) / 2`` clamped at 0,
            so obtuse pairs drop their edge), ``"scale_umbrella"`` (``1 / |e|``) or ``"kernel"``
            (``exp(-|e|² / sigma²)``, ``sigma`` default the mean edge length), the symmetric
            weights of :func:`torchsurf.ops.halfedge_weights`.

    Returns:
        :class:`Graphs` with B graphs; edges of weight 0 are left out.
    """
    check_meshes(meshes, "mesh_graph")
    if weights not in MESH_WEIGHTS:
        raise InputError(f"mesh graph weights must be one of {MESH_WEIGHTS}, got {weights!r}")
    w = halfedge_weights(meshes, weights, sigma, clamp_negative=True)[0::2]  # symmetric: one per edge
    keep = w > 0
    return Graphs(meshes.topology.edges[keep], w[keep].detach(), meshes.topology.vertex_ptr.clone())
