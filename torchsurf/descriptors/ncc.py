"""Normal-controlled coordinates (Wang et al.; thesis (1.30)-(1.33), spec ch. 3 §2.2)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError
from ..linalg import spmm
from ..ops.geometry import rowdot, vertex_normals
from ..structures.meshes import Meshes, check_meshes
from .rings import closed_ring_vertices
from .weights import identity_minus, projected_mean_value_weights, row_normalize


@dataclass(frozen=True)
class NormalControlledCoordinates:
    """Encoded NCC of a packed batch.

    Attributes:
        operator: (V, V) coalesced sparse COO ``N_w = I - W`` with the projected mean-value
            weights (not symmetric, ``N_w 1 = 0``).
        delta: (V, 3) ``delta_N = N_w V``; parallel to ``normals`` on interior vertices.
        signature: (V,) ``h_i = <delta_N_i, n_i>``, the signed "normal signature" that the
            decoder's normal update multiplies with the current normal (spec §6.2).
        normals: (V, 3) unit normals used for the projection.
        interior: (V,) bool, vertices with a closed one-ring (where ``delta_N || n`` holds).
        fallback: (V,) bool, rows whose weights were replaced by uniform ones.
    """

    operator: torch.Tensor
    delta: torch.Tensor
    signature: torch.Tensor
    normals: torch.Tensor
    interior: torch.Tensor
    fallback: torch.Tensor


def normal_controlled_coordinates(meshes: Meshes, normals: torch.Tensor | None = None) -> NormalControlledCoordinates:
    """NCC: mean-value weights of each ring projected on the plane through ``v_i`` normal to ``n_i``.

    Mean-value coordinates reproduce ``v_i`` from the projected ring, so on interior vertices
    ``delta_N_i = -(sum_j w_ij <v_j - v_i, n_i>) n_i`` is normal whatever ``n_i`` is (up to
    rounding). Boundary fans use the corners they have; their ``delta_N`` is not normal and
    they are meant to be Dirichlet vertices of the decode.

    Args:
        meshes: the source batch.
        normals: (V, 3) unit normals; default the area-weighted vertex normals (spec §1 [D]).
    """
    check_meshes(meshes, "normal_controlled_coordinates")
    v = meshes.verts_packed()
    if normals is None:
        normals = vertex_normals(v, meshes.faces_packed(), "area")
    elif not isinstance(normals, torch.Tensor) or normals.shape != v.shape:
        raise InputError(f"normal_controlled_coordinates: normals must be a {tuple(v.shape)} tensor, got "
                         f"{tuple(normals.shape) if isinstance(normals, torch.Tensor) else type(normals).__name__}")
    normals = normals.to(v)
    topo = meshes.topology
    w, fallback = row_normalize(projected_mean_value_weights(v, topo, normals), topo, signed=True)
    operator = identity_minus(w, topo)
    delta = spmm(operator, v)
    return NormalControlledCoordinates(operator, delta, rowdot(delta, normals), normals,
                                       closed_ring_vertices(topo), fallback)
