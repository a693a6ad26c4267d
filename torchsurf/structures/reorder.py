"""Locality: vertex and face orders that keep a mesh's neighbours close in memory.

A mesh read from a file or subdivided often numbers its vertices so that the neighbours of a
vertex lie far apart; every gather and scatter of an operator then misses the cache. Reverse
Cuthill-McKee (scipy) numbers the vertices of each mesh so that edges join nearby indices, and
the faces are then sorted by their first vertex. The permutation depends on the faces only, so
it is computed once per topology and cached there; results on the reordered batch equal those on
the input up to the permutation, and :class:`Reordering` maps them back to the input's order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

#: Batches with fewer vertices are left in their order: their arrays stay in cache anyway
#: (``scripts/bench_operators.py`` measures the gain by size).
REORDER_MIN_VERTS = 100_000


@dataclass(frozen=True)
class Reordering:
    """Permutations of a batch's packed vertices and faces; mesh blocks stay where they were.

    Attributes:
        vertex: (V,) long, new vertex ``i`` is input vertex ``vertex[i]``.
        face: (F,) long, new face ``k`` is input face ``face[k]`` (same corner order).
        vertex_inverse, face_inverse: the inverse permutations (input index -> new index).
    """

    vertex: torch.Tensor
    face: torch.Tensor
    vertex_inverse: torch.Tensor
    face_inverse: torch.Tensor

    def verts_from_input(self, x: torch.Tensor) -> torch.Tensor:
        """Per-vertex data (V, ...) in the input's order -> the reordered batch's order."""
        return x.index_select(0, self.vertex)

    def verts_to_input(self, x: torch.Tensor) -> torch.Tensor:
        """Per-vertex data (V, ...) of the reordered batch -> the input's order."""
        return x.index_select(0, self.vertex_inverse)

    def faces_from_input(self, x: torch.Tensor) -> torch.Tensor:
        """Per-face data (F, ...) in the input's order -> the reordered batch's order."""
        return x.index_select(0, self.face)

    def faces_to_input(self, x: torch.Tensor) -> torch.Tensor:
        """Per-face data (F, ...) of the reordered batch -> the input's order."""
        return x.index_select(0, self.face_inverse)


def _inverse(perm: torch.Tensor) -> torch.Tensor:
    return torch.empty_like(perm).scatter_(0, perm, torch.arange(perm.numel(), device=perm.device))


def locality_order(topo, vertex_batch: torch.Tensor) -> tuple[Reordering, torch.Tensor]:
    """Reverse Cuthill-McKee order of the vertices of each mesh, faces by their first vertex.

    Args:
        topo: :class:`~torchsurf.structures.topology.Topology` of the packed faces.
        vertex_batch: (V,) long mesh index of each vertex.
    Returns:
        the :class:`Reordering` and the (F, 3) faces renumbered into the new order.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    n, dev = topo.n_verts, topo.device
    e = topo.edges.cpu().numpy()
    both = np.concatenate([e, e[:, ::-1]])
    g = csr_matrix((np.ones(len(both), dtype=np.int8), (both[:, 0], both[:, 1])), shape=(n, n))
    rcm = torch.as_tensor(reverse_cuthill_mckee(g, symmetric_mode=True).astype(np.int64), device=dev)
    # RCM walks the components in its own order: a stable sort by mesh keeps each mesh's block
    vertex = rcm.index_select(0, torch.argsort(vertex_batch.index_select(0, rcm), stable=True))
    vertex_inverse = _inverse(vertex)
    faces = vertex_inverse.index_select(0, topo.faces.reshape(-1)).view(-1, 3)
    face = torch.argsort(faces.min(1).values, stable=True)  # within a mesh's block, as the vertices
    return Reordering(vertex, face, vertex_inverse, _inverse(face)), faces.index_select(0, face)
