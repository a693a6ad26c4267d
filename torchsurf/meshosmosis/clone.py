"""Mesh cloning via osmosis in Euclidean coordinates, thesis Algorithm 5 (spec §1):
:func:`clone_mesh`.

S1 aligns the patch ``P`` to the ROI (:mod:`.clone_align`), S2 maps both onto ``[0, 1]^2``
(:mod:`.clone_square`), S3 fuses them into ``C_Omega`` (:mod:`.clone_mix`). On ``C_Omega`` the
coordinates evolve by graph osmosis (:func:`torchsurf.osmosis.evolve_graph`) from ``u0`` (7.12)
with the drift (7.11) (:mod:`.clone_fields`): the steady state keeps the ROI's shape on Ext, the
patch's on Int, and blends them on Tr. ``V* = u + m`` is stitched into ``M1 \\ ROI``
(:mod:`.clone_stitch`).

Boundary mode: ``"dirichlet"`` (default) fixes ``dOmega`` to ``u_ROI``, so ``dROI*`` lies exactly
on the old ROI boundary and the output is watertight (seam gap 0); ``"neumann"`` is the thesis's
no-flux evolution, whose mass conservation moves ``dROI`` by about ``(c - 1)(V - m)``; the
outer ring of faces then follows (the mesh stays connected) and ``info["seam_gap"]`` reports the
largest displacement of a ``dROI*`` vertex from the old boundary.

The combinatorial steps run on the host in float64; the result is on the target's device.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from ..errors import InputError, MeshError
from ..ops.geometry import mean_edge_length
from ..ops.graphs import mesh_graph
from ..osmosis.graph import GraphOsmosisResult, evolve_graph
from ..structures.meshes import Meshes, check_meshes
from ..texture.region import Region, extract_region, selected_vertices
from .clone_align import align_patch, default_pair, oriented_loops
from .clone_fields import (
    EXT,
    INT,
    TR,
    clone_theta,
    initial_data,
    partition,
    piecewise_linear,
    positivity_offset,
    ring_distance,
)
from .clone_mix import mixed_triangulation
from .clone_params import CloneParams, load_clone_params
from .clone_square import square_map
from .clone_stitch import stitch


@dataclass(frozen=True)
class CloneResult:
    """Output of :func:`clone_mesh`.

    Attributes:
        mesh: ``M*`` (batch of one, float64, on the target's device). The target's vertices keep
            their ids (ROI vertices moved), new ``C_Omega`` nodes and fan centroids follow.
        info: JSON-ready numbers: ``seam_gap`` (absolute and ``seam_gap_rel`` in mean target edge
            lengths), ``c`` (median of ``u* / u_ROI`` on Ext), ``iterations``, ``converged``,
            ``residual``, ``scale``, ``offset``, counts and ``seconds``.
        node_ids: (n_C,) long, the vertex of ``mesh`` of each ``C_Omega`` node.
        classes: (n_C,) long, ``EXT = 0``, ``TR = 1``, ``INT = 2`` per node.
        evolution: the core's :class:`~torchsurf.osmosis.graph.GraphOsmosisResult`.
    """

    mesh: Meshes
    info: dict
    node_ids: torch.Tensor
    classes: torch.Tensor
    evolution: GraphOsmosisResult

    def report(self) -> dict:
        return dict(self.info)


def _disk(mesh: Meshes, selection, what: str) -> Region:
    """The disk region of ``mesh`` a ``selection`` names: a Region, a (V,) bool vertex mask, a
    1-D tensor of vertex ids, or ``None`` (the whole mesh)."""
    if isinstance(selection, Region):
        return selection
    if selection is None:
        mask = torch.ones(mesh.verts_packed().shape[0], dtype=torch.bool)
    else:
        sel = torch.as_tensor(selection).cpu()
        if sel.dtype != torch.bool and not sel.numel():
            raise InputError(f"the {what} vertex ids are empty")
        mask = selected_vertices(sel, mesh.verts_packed().shape[0], f"the {what}")
    try:
        return extract_region(mesh, vertex_mask=mask)
    except MeshError as exc:
        raise MeshError(exc.problem, f"{what}: {exc}", exc.indices) from None


def _local(mesh: Meshes, region: Region, pair):
    """(verts (n, 3), faces (F, 3), loop (b,), pair) of a region in its own ids (``pair``
    translated, -1 for vertices outside the region)."""
    n = mesh.verts_packed().shape[0]
    local = torch.full((n,), -1, dtype=torch.long)
    local[region.vertices] = torch.arange(region.vertices.numel())
    verts = mesh.verts_packed().detach().cpu().to(torch.float64)[region.vertices]
    faces = local[mesh.faces_packed().cpu()[region.faces]]
    if pair is not None:
        pair = [int(local[int(v)]) if 0 <= int(v) < n else -1 for v in pair]
    return verts, faces, local[region.loop], pair


def run_clone(target: Meshes, roi, source: Meshes, patch, params: CloneParams,
              progress: bool = False) -> CloneResult:
    """:func:`clone_mesh` with a ready :class:`~torchsurf.meshosmosis.clone_params.CloneParams`."""
    t0 = time.perf_counter()
    seconds = {}
    check_meshes(target, "clone_mesh")
    check_meshes(source, "clone_mesh")
    if len(target) != 1 or len(source) != 1:
        raise InputError(f"clone_mesh takes one target and one source mesh, got batches of {len(target)} and "
                         f"{len(source)}")
    region = _disk(target, roi, "ROI")
    on_border = target.topology.is_boundary_vertex.cpu()[region.vertices]
    if bool(on_border.any()):
        bad = region.vertices[on_border]
        raise MeshError("roi_touches_border", f"the ROI touches the border of the open target mesh at vertices "
                        f"{bad[:10].tolist()}; choose a ROI inside the mesh", bad.tolist())
    p_region = _disk(source, patch, "patch")
    r_verts, r_faces, r_loop, r_pair = _local(target, region, params.roi_pair)
    p_verts, p_faces, p_loop, p_pair = _local(source, p_region, params.patch_pair)
    if params.pairs == "direction":
        r_pair = r_pair or default_pair(r_verts, r_faces, r_loop, params.direction)
        p_pair = p_pair or default_pair(p_verts, p_faces, p_loop, params.direction)
    r_loop, p_loop = oriented_loops(r_loop, r_pair, p_loop, p_pair)
    scale = 1.0
    if params.align:
        alignment = align_patch(r_verts, r_faces, r_loop, p_verts, p_faces, p_loop, params.center)
        p_verts, scale = alignment.apply(p_verts), alignment.scale
    t1 = time.perf_counter()
    seconds["align"] = t1 - t0
    sq_roi = square_map(r_verts, r_faces, r_loop, params.param_weights, "ROI")
    sq_p = square_map(p_verts, p_faces, p_loop, params.param_weights, "patch")
    t2 = time.perf_counter()
    seconds["parametrize"] = t2 - t1
    mix = mixed_triangulation(sq_p.uv, sq_p.faces, sq_roi.uv, params.merge_tol)
    t3 = time.perf_counter()
    seconds["mix"] = t3 - t2
    n_c = mix.uv.shape[0]
    x_roi = piecewise_linear(mix, mix.roi_id, sq_roi, sq_roi.verts)
    x_p = piecewise_linear(mix, mix.patch_id, sq_p, sq_p.verts)
    rings = ring_distance(mix.faces, n_c)
    classes = partition(rings, params.n_ext, params.n_tr)
    if not bool((classes == INT).any()):
        raise InputError(f"no Int nodes: the mixed triangulation is only {int(rings.max()) + 1} rings deep, so "
                         f"n_ext + n_tr = {params.n_ext + params.n_tr} leaves nothing of the patch; lower them")
    m = positivity_offset(torch.cat([sq_roi.verts, sq_p.verts]), params.offset, params.eps)
    u_roi, u_p = x_roi - m, x_p - m
    u0 = initial_data(u_roi, u_p, classes)
    graph = mesh_graph(Meshes(u0 + m, mix.faces, validate=False), params.weights, params.sigma)
    theta = clone_theta(u_roi, u_p, classes, graph.edges.T)
    fixed = rings == 0 if params.boundary == "dirichlet" else None
    t4 = time.perf_counter()
    seconds["fields"] = t4 - t3
    evo = evolve_graph(graph, u0, theta, params.tau, params.scheme, params.tol, params.max_steps, fixed, progress)
    t5 = time.perf_counter()
    seconds["evolve"] = t5 - t4
    x_out = evo.u + m
    if fixed is not None:
        x_out[fixed] = x_roi[fixed]  # the exact old boundary (u - m + m would round)
    n_roi = region.vertices.numel()
    own = (mix.roi_id >= 0) & (mix.roi_id < n_roi)
    node_global = torch.where(own, region.vertices[mix.roi_id.clamp(0, n_roi - 1)], torch.full_like(mix.roi_id, -1))
    faces = target.faces_packed().cpu()
    out = stitch(target.verts_packed().detach().cpu().to(torch.float64), faces[~region.faces],
                 region.vertices[r_loop], node_global, x_out, mix.faces)
    mesh = Meshes(out.verts, out.faces, allow=("degenerate_faces",)).to(target.device)
    seconds["stitch"] = time.perf_counter() - t5
    seconds["total"] = time.perf_counter() - t0
    bnd = out.boundary_nodes
    gap = float((x_out[bnd] - x_roi[bnd]).norm(dim=1).max())
    h = float(mean_edge_length(target.verts_packed().detach().cpu().to(torch.float64), target.topology))
    ratio = evo.u[classes == EXT] / u_roi[classes == EXT]
    info = {"boundary": params.boundary, "seam_gap": gap, "seam_gap_rel": gap / h, "mean_edge_length": h,
            "c": float(ratio.median()), "iterations": int(evo.iterations[0]), "converged": bool(evo.converged[0]),
            "residual": float(evo.residual[0]), "scale": scale, "offset": m.tolist(),
            "param_weights": {"roi": sq_roi.weights, "patch": sq_p.weights},
            "counts": {"roi_vertices": n_roi, "roi_faces": int(region.faces.sum()),
                       "patch_vertices": int(p_region.vertices.numel()), "patch_faces": int(p_region.faces.sum()),
                       "split_edges": {"roi": sq_roi.n_split, "patch": sq_p.n_split},
                       "mixed_vertices": n_c, "mixed_faces": int(mix.faces.shape[0]),
                       "inserts": {k: v for k, v in mix.counts.items() if k != "patch_faces"},
                       "ext": int((classes == EXT).sum()), "tr": int((classes == TR).sum()),
                       "int": int((classes == INT).sum()), "fan_centroids": out.n_centroids,
                       "output_vertices": int(out.verts.shape[0]), "output_faces": int(out.faces.shape[0])},
            "seconds": seconds}
    return CloneResult(mesh, info, out.node_ids, classes, evo)


def clone_mesh(target: Meshes, roi, source: Meshes, patch=None, *, progress: bool = False,
               **options) -> CloneResult:
    """Clone the patch ``P`` of ``source`` into the ROI of ``target`` (thesis Algorithm 5).

    Args:
        target: ``M1``, one mesh; roi: its ROI, a disk not touching an open border: a (V1,) bool
            vertex mask, a 1-D tensor of vertex ids or a :class:`~torchsurf.texture.region.Region`
            (the faces whose three corners are selected).
        source: ``M2``, one mesh; patch: ``P`` in the same forms, ``None`` for all of ``source``
            (then ``source`` must be a disk).
        progress: show the evolution's progress bar.
        **options: :class:`~torchsurf.meshosmosis.clone_params.CloneParams` fields (``n_ext``,
            ``n_tr``, ``boundary``, ``tau``, ``tol``, ``roi_pair``, ...).

    Returns:
        :class:`CloneResult`.
    Raises:
        MeshError: ``region_not_disk`` (ROI or patch), ``roi_touches_border``,
            ``inconsistent_orientation`` (boundary pairs), ``too_few_boundary_vertices``.
        InputError: bad parameters (``n_tr = 0``), no Int nodes, ``offset="none"`` on
            non-positive coordinates.
    """
    return run_clone(target, roi, source, patch, load_clone_params(options), progress)
