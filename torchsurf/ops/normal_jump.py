"""Edge-by-face normal-jump operator ``D`` of thesis (2.2)."""

from __future__ import annotations

import torch

from ..structures.meshes import Meshes, check_meshes
from .assembly import normal_jump_pattern
from .geometry import edge_lengths


def normal_jump_operator(meshes: Meshes) -> torch.Tensor:
    """(E, F) sparse COO ``D``: for an interior edge ``e`` with faces ``a < b``,
    ``D[e, a] = +l_e`` and ``D[e, b] = -l_e``, so ``(D N)_e = l_e (N_a - N_b)``; boundary edges
    give zero rows. Values depend on the vertices through the edge lengths only."""
    check_meshes(meshes, "normal_jump_operator")
    topo = meshes.topology
    interior = topo.edge_faces[:, 1] >= 0
    length = edge_lengths(meshes.verts_packed(), topo.edges)[interior]
    return normal_jump_pattern(topo).build(torch.stack([length, -length], 1).reshape(-1))
