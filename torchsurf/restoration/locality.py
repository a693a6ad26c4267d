"""The restoration solved on a batch renumbered for locality, with inputs and results in the
user's order.

On large meshes every gather and scatter of an ADMM iteration misses the cache when neighbours
lie far apart in memory; :meth:`~torchsurf.structures.Meshes.reordered` renumbers the vertices
(reverse Cuthill-McKee) and faces once per topology. The solver then runs on that batch, and
:class:`SolverOrder` maps the per-vertex, per-face and per-edge data both ways.
"""

from __future__ import annotations

import dataclasses

import torch

from ..loop import RunResult
from ..structures.meshes import Meshes
from .energy import interior_edges

#: State entries by the rows they index (the rest are per mesh).
VERTEX_KEYS, FACE_KEYS, EDGE_KEYS = ("verts",), ("normals", "rho2"), ("rho1", "sharp", "lengths")
#: Edge entries that carry the sign of the jump ``N_a - N_b`` (faces ``a < b``).
SIGNED_EDGE_KEYS = ("rho1",)


class SolverOrder:
    """The locality order of ``meshes`` (its meshes of at least ``min_verts`` vertices
    renumbered) and the maps between it and the input's order.

    Attributes:
        meshes: the input batch; solver: the same batch renumbered (the order is cached on the
            input's topology, so a second call only permutes the vertices).
        edge_from_input: (E,) long, input edge of each of the solver's edges.
    """

    def __init__(self, meshes: Meshes, min_verts: int = 0):
        self.meshes = meshes
        self.solver, self.order = meshes.reordered(min_verts)
        n = meshes.topology.n_verts
        ends = self.order.vertex.index_select(0, self.solver.topology.edges.reshape(-1)).view(-1, 2)
        keys = torch.minimum(ends[:, 0], ends[:, 1]) * n + torch.maximum(ends[:, 0], ends[:, 1])
        inp = meshes.topology.edges  # sorted by key, so a key's position is its edge id
        self.edge_from_input = torch.searchsorted(inp[:, 0] * n + inp[:, 1], keys)

    def to_solver(self, verts: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, lock: torch.Tensor):
        """The solver's batch and the inputs of :func:`restore` in its order: ``verts`` and
        ``target`` (V, 3), ``mask`` (V,), ``lock`` (E,) over the input topology's edges."""
        o = self.order
        verts = o.verts_from_input(verts)
        return (self.solver.with_verts(verts), verts, o.verts_from_input(target), o.verts_from_input(mask),
                lock.index_select(0, self.edge_from_input))

    def to_input(self, result: RunResult, verts: torch.Tensor, edge_batch: torch.Tensor):
        """``(result, verts, edge_batch)`` mapped to the input's order: the run's final state,
        the output vertices (V, 3) and the mesh of each interior edge (E_int,)."""
        o = self.order
        ids, face_a, face_b = interior_edges(self.solver)
        edge_order = torch.argsort(self.edge_from_input.index_select(0, ids))  # input interior edges ascend
        sign = torch.where(o.face.index_select(0, face_a) < o.face.index_select(0, face_b), 1.0, -1.0)
        state = dict(result.state)
        for key in VERTEX_KEYS:
            state[key] = o.verts_to_input(state[key])
        for key in FACE_KEYS:
            state[key] = o.faces_to_input(state[key])
        for key in EDGE_KEYS:
            x = state[key]
            if key in SIGNED_EDGE_KEYS:
                x = x * sign.to(x.dtype)[:, None]
            state[key] = x.index_select(0, edge_order)
        return (dataclasses.replace(result, state=state), o.verts_to_input(verts),
                edge_batch.index_select(0, edge_order))
