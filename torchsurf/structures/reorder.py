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


def locality_order(topo, min_verts: int = 0) -> tuple[Reordering, torch.Tensor]:
    """Reverse Cuthill-McKee order of the vertices of each mesh with at least ``min_verts``
    vertices, its faces by their first vertex; smaller meshes keep their vertex and face order.

    Each mesh gets the order it gets alone (one RCM per mesh block: scipy's order of a mesh
    depends on the other components of a graph), so a batch solves as its meshes do one by one.

    Args:
        topo: :class:`~torchsurf.structures.topology.Topology` of the packed faces (its
            ``vertex_ptr`` gives the mesh blocks).
        min_verts: meshes below this size keep their order.
    Returns:
        the :class:`Reordering` and the (F, 3) faces renumbered into the new order.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    n, dev = topo.n_verts, topo.device
    e = topo.edges.cpu().numpy()
    both = np.concatenate([e, e[:, ::-1]])
    g = csr_matrix((np.ones(len(both), dtype=np.int8), (both[:, 0], both[:, 1])), shape=(n, n))
    ptr = topo.vertex_ptr.tolist()
    blocks = [reverse_cuthill_mckee(g[a:b, a:b], symmetric_mode=True).astype(np.int64) + a if b - a >= min_verts
              else np.arange(a, b, dtype=np.int64) for a, b in zip(ptr[:-1], ptr[1:])]
    vertex = torch.as_tensor(np.concatenate(blocks) if blocks else np.zeros(0, dtype=np.int64), device=dev)
    vertex_inverse = _inverse(vertex)
    faces = vertex_inverse.index_select(0, topo.faces.reshape(-1)).view(-1, 3)
    # a reordered mesh's faces by their first vertex, the others' as they were; mesh blocks stay
    nv = topo.vertex_ptr.diff()
    mesh = torch.repeat_interleave(torch.arange(nv.numel(), device=dev), nv, output_size=n).index_select(
        0, topo.faces[:, 0])
    moved = (nv >= min_verts).index_select(0, mesh)
    span = max(n, topo.faces.shape[0]) + 1
    within = torch.where(moved, faces.min(1).values, torch.arange(faces.shape[0], device=dev))
    face = torch.argsort(mesh * span + within, stable=True)
    return Reordering(vertex, face, vertex_inverse, _inverse(face)), faces.index_select(0, face)
