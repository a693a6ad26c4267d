"""Laplacian coordinates ``delta_L = L_w V`` (thesis (1.28); spec ch. 3 §2.1, ch. 1 §4.1)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError
from ..linalg import spmm
from ..ops.laplacian import WEIGHTS, halfedge_weights
from ..structures.meshes import Meshes, check_meshes
from .weights import identity_minus, row_normalize


@dataclass(frozen=True)
class LaplacianCoordinates:
    """Encoded Laplacian coordinates of a packed batch.

    Attributes:
        operator: (V, V) coalesced sparse COO ``L_w = I - W``, ``W`` row-stochastic and in
            general not symmetric; ``L_w 1 = 0`` (rows of vertices without edges are zero).
        delta: (V, 3) ``L_w V``: ``v_i - sum_j w_ij v_j``, pointing from the weighted
            neighbour average to ``v_i``.
        weights: the raw weight kind (see :func:`torchsurf.ops.halfedge_weights`).
        fallback: (V,) bool, rows whose raw weights summed to ``<= 0`` and were replaced by
            uniform ones (see :data:`~torchsurf.descriptors.weights.FALLBACK_RTOL`).
    """

    operator: torch.Tensor
    delta: torch.Tensor
    weights: str
    fallback: torch.Tensor


def laplacian_coordinates(meshes: Meshes, weights: str = "cotan") -> LaplacianCoordinates:
    """Laplacian coordinates with row-normalised weights (spec §1: ``L_w = I - W``).

    Args:
        meshes: the source batch (its vertices are encoded).
        weights: raw weights before normalisation: ``"cotan"`` (default, spec [D]; falls back
            to uniform on rows whose cotangent sum is not positive), ``"uniform"`` (the
            umbrella operator), ``"scale_umbrella"``, ``"kernel"`` or ``"mean_value"``.
            Area factors cancel in the normalisation, which keeps ``L_w`` invariant under
            similarities (Prop. 3.1.1).
    """
    check_meshes(meshes, "laplacian_coordinates")
    if weights not in WEIGHTS:
        raise InputError(f"laplacian_coordinates: weights must be one of {WEIGHTS}, got {weights!r}")
    topo = meshes.topology
    w, fallback = row_normalize(halfedge_weights(meshes, weights), topo)
    operator = identity_minus(w, topo)
    return LaplacianCoordinates(operator, spmm(operator, meshes.verts_packed()), weights, fallback)
