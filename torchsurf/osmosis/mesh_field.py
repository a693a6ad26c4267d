"""Editing data on meshes by graph osmosis without moving the geometry (thesis §5.6, spec ch. 5-6
§3.6): shadow-like regions removed from a colour field, and a field rebuilt from its drift.

A field ``f (N, C)`` on the vertices (e.g. RGB in ``[0, 1]``) is offset to ``f + offset > 0``
and evolved from ``u0`` (``f`` itself, or its per-channel mean for the reconstruction
experiment of Fig. 5.5) under the canonical drift of ``v = f + offset``. With a ``shadow``
vertex set ``V_S`` the drift is switched off on the band ``V_b`` of vertices within ``band``
rings of ``∂V_S`` (an edge keeps its drift only if **both** endpoints are outside ``V_b``, the
thesis's graph rule); the band's pure diffusion balances the levels inside and outside the
shadow (and over-smooths the band itself, the defect ch. 6 addresses on images). Without a
shadow the steady state is ``(mean(u0) / mean(v)) v``: the field is rebuilt from its drift.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import Tensor

from ..config import check_choices, check_positive, load_dataclass
from ..errors import InputError
from ..ops.geometry import mean_edge_length
from ..ops.graphs import MESH_WEIGHTS, mesh_graph
from ..structures.graphs import Graphs, cut_vertices, dilate
from ..structures.meshes import Meshes, check_meshes
from .drift import edge_drift_mask
from .graph import (
    GRAPH_SCHEMES,
    GraphOsmosisResult,
    channel_mass,
    evolve_graph,
    graph_theta,
)
from .nonlocal_graph import mesh_nonlocal_graph

INITS = ("field", "constant")
WEIGHTS = (*MESH_WEIGHTS, "nonlocal")


@dataclass(frozen=True)
class MeshFieldParams:
    """Settings of :func:`edit_mesh_field` (spec ch. 5-6 §3.5-3.6 defaults).

    Attributes:
        weights: mesh graph weights (:func:`~torchsurf.ops.mesh_graph`; uniform by default:
            symmetric, positive, so P2/P3 hold on any mesh), or ``"nonlocal"``: the kernel graph
            of :func:`~torchsurf.osmosis.mesh_nonlocal_graph` (§5.3).
        eps_edges, support: the non-local kernel scale in mean edge lengths of each mesh, and its
            support in units of the scale.
        band: rings of the drift-free band around the shadow boundary (``>= 1``).
        init: ``"field"`` (``u0 = f``) or ``"constant"`` (``u0`` = the per-channel mean of ``f``).
        offset: added to ``f`` before the evolution, removed after it (``> 0`` for colours with zeros).
        scheme, tau, tol, max_steps: the evolution (:func:`~torchsurf.osmosis.evolve_graph`).
    """

    weights: str = "uniform"
    eps_edges: float = 2.0
    support: float = 3.0
    band: int = 1
    init: str = "field"
    offset: float = 0.01
    scheme: str = "implicit"
    tau: float = 1e3
    tol: float = 1e-8
    max_steps: int = 200

    def __post_init__(self):
        check_choices(self, {"weights": WEIGHTS, "init": INITS, "scheme": GRAPH_SCHEMES}, "mesh-field")
        check_positive(self, ("tau", "offset", "eps_edges", "support"), "mesh-field")
        for name in ("band", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"mesh-field parameter {name} must be an integer >= 1, got {value!r}")
        if not self.tol >= 0:
            raise InputError(f"mesh-field parameter tol must be >= 0, got {self.tol}")

    def replace(self, **changes) -> MeshFieldParams:
        """A copy with ``changes`` applied (validated)."""
        return load_mesh_field_params(self, changes)


#: named presets (``None`` gives the defaults, which ``configs/osmosis-mesh-field.yaml`` holds).
PRESETS: dict[str, dict] = {"mesh-field": {}}


def load_mesh_field_params(source: str | os.PathLike | Mapping | MeshFieldParams | None = None,
                           overrides: Mapping | None = None) -> MeshFieldParams:
    """Parameters from a preset name, a YAML file, a mapping or a params object, then ``overrides``."""
    return load_dataclass(MeshFieldParams, source, overrides, "mesh-field", PRESETS)


def mesh_graph_of(meshes: Meshes, prm: MeshFieldParams) -> Graphs:
    """The graph of ``prm.weights`` on the batch (non-local: ``eps = eps_edges`` mean edge lengths)."""
    if prm.weights != "nonlocal":
        return mesh_graph(meshes, prm.weights)
    eps = prm.eps_edges * mean_edge_length(meshes.verts_packed().detach(), meshes.topology, meshes.edge_batch,
                                           len(meshes))
    return mesh_nonlocal_graph(meshes, eps, prm.support)


def ring_band(graph: Graphs, region: Tensor, rings: int = 1) -> Tensor:
    """``(N,)`` bool: vertices fewer than ``rings`` hops from an endpoint of an edge joining
    ``region (N,)`` bool and its complement (``rings = 1``: those endpoints)."""
    return dilate(graph.edges, cut_vertices(graph.edges, region), rings - 1)


@dataclass
class MeshFieldResult:
    """Outcome of :func:`edit_mesh_field`.

    Attributes:
        field: ``(N, C)`` edited field (offset removed; not clipped).
        band: ``(N,)`` bool drift-free band (all ``False`` without a shadow).
        evolution: the :class:`~torchsurf.osmosis.GraphOsmosisResult`.
        params: the settings used.
    """

    field: Tensor
    band: Tensor
    evolution: GraphOsmosisResult
    params: MeshFieldParams

    def report(self) -> dict:
        return {"params": dataclasses.asdict(self.params), "band_vertices": int(self.band.sum()),
                **self.evolution.report()}


def edit_mesh_field(meshes: Meshes, field: Tensor, shadow: Tensor | None = None,
                    params: MeshFieldParams | Mapping | str | None = None, progress: bool = False) -> MeshFieldResult:
    """Remove a shadow-like region from a vertex field, or rebuild the field from its drift.

    Args:
        meshes: the batch carrying the field (its geometry is not changed).
        field: ``(N, C)`` (or ``(N,)``) vertex values ``>= 0`` after ``params.offset`` is added.
        shadow: ``(N,)`` bool shadowed vertices ``V_S``, or ``None`` (canonical drift everywhere).
        params: :class:`MeshFieldParams`, a mapping, a preset name or a YAML path.

    Raises:
        InputError: shapes, ``field + offset <= 0``, an empty or full shadow.
    """
    check_meshes(meshes, "edit_mesh_field")
    prm = params if isinstance(params, MeshFieldParams) else load_mesh_field_params(params)
    n = meshes.verts_packed().shape[0]
    f = torch.as_tensor(field)
    f = f[:, None] if f.dim() == 1 else f
    if f.dim() != 2 or f.shape[0] != n or not f.is_floating_point():
        raise InputError(f"edit_mesh_field: field must be (N, C) float with N = {n} vertices, got {tuple(f.shape)}")
    f = f.to(device=meshes.device, dtype=meshes.dtype)
    graph = mesh_graph_of(meshes, prm)
    v = f + prm.offset
    theta = graph_theta(graph, v)
    band = torch.zeros(n, dtype=torch.bool, device=meshes.device)
    if shadow is not None:
        s = torch.as_tensor(shadow, device=meshes.device)
        if s.dtype != torch.bool or s.shape != (n,):
            raise InputError(f"edit_mesh_field: shadow must be an ({n},) bool vertex mask, got {s.dtype} {tuple(s.shape)}")
        if not bool(s.any()) or bool(s.all()):
            raise InputError("edit_mesh_field: the shadow mask must select some but not all vertices")
        band = ring_band(graph, s, prm.band)
        theta = theta * edge_drift_mask(~band, graph.edges.T, "both")
    u0 = v
    if prm.init == "constant":  # each mesh's channel means
        u0 = (channel_mass(graph, v) / meshes.num_verts_per_mesh().to(v)[:, None])[graph.vertex_batch]
    evolution = evolve_graph(graph, u0, theta, prm.tau, prm.scheme, prm.tol, prm.max_steps, progress=progress)
    return MeshFieldResult(evolution.u - prm.offset, band, evolution, prm)
