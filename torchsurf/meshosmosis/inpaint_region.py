"""The ROI of mesh inpainting and the vertex sets built from it (spec ch. 7 §2.1, §2.4-§2.5).

One mesh per call (a batch of one). Sets are (V,) bool vertex masks; distances are BFS hops
along mesh edges. The ROI holds every corrupted vertex **including its rim**; its closed star
(the faces with a corner in the ROI) must be one topological disk away from the mesh border
(spec pitfall 3).
"""

from __future__ import annotations

import torch

from ..errors import InputError, MeshError, format_indices
from ..structures.graphs import cut_vertices, hop_distance
from ..structures.graphs import dilate as dilate_edges
from ..structures.meshes import Meshes
from ..texture.region import extract_region, selected_vertices


def ring_distance(mesh: Meshes, seeds: torch.Tensor) -> torch.Tensor:
    """(V,) long BFS hops from the nearest vertex of ``seeds`` (V,) bool; ``-1`` where no seed
    is reachable (another component, or no seed at all)."""
    return hop_distance(mesh.topology.edges, mesh.verts_packed().shape[0], seeds)


def dilate(mesh: Meshes, mask: torch.Tensor, rings: int) -> torch.Tensor:
    """(V,) bool: ``mask`` (V,) bool grown by ``rings >= 0`` edge rings."""
    return dilate_edges(mesh.topology.edges, mask, rings)


def outer_rim(mesh: Meshes, region: torch.Tensor) -> torch.Tensor:
    """(V,) bool: vertices of ``region`` (V,) bool with a neighbour outside it (``∂M_S``, §2.5 [D])."""
    return cut_vertices(mesh.topology.edges, region) & region


def check_roi(mesh: Meshes, roi, where: str = "inpaint_mesh") -> torch.Tensor:
    """Validated (V,) bool ROI of a one-mesh batch (an empty ROI passes: the identity).

    Args:
        roi: (V,) bool mask, or (k,) integer vertex ids (0-based).

    Raises:
        InputError: bad shape or dtype, ids out of range, an ROI with every vertex of a
            connected component (nothing left to guide the osmosis).
        MeshError: ``problem="roi_on_border"`` (an ROI vertex on the border of an open mesh) or
            ``"roi_not_disk"`` (its closed star is not one disk: several parts, holes, pinches).
    """
    roi = roi.to(mesh.device) if isinstance(roi, torch.Tensor) else torch.as_tensor(roi, device=mesh.device)
    mask = selected_vertices(roi, mesh.verts_packed().shape[0], f"{where}: roi")
    if not bool(mask.any()):
        return mask
    topo = mesh.topology
    comp = topo.components
    full = torch.bincount(comp[mask], minlength=topo.n_components) == torch.bincount(comp, minlength=topo.n_components)
    if bool(full.any()):
        raise InputError(f"{where}: the ROI covers all of connected component {int(torch.nonzero(full)[0, 0])} "
                         f"({'the whole mesh' if topo.n_components == 1 else 'a whole component'}); osmosis needs "
                         "known data outside it")
    border = mask & topo.is_boundary_vertex
    if bool(border.any()):
        ids = torch.nonzero(border).reshape(-1).tolist()
        raise MeshError("roi_on_border", f"{where}: the ROI touches the border of the open mesh at vertices "
                        f"{format_indices(ids, 5)}; fill the hole first (roi='holes') or shrink the ROI", ids)
    star = mask[mesh.faces_packed()].any(1)
    try:
        extract_region(mesh, face_mask=star)
    except MeshError as exc:
        raise MeshError("roi_not_disk", f"{where}: the ROI must be one disk-like region: {exc}") from None
    return mask


def anchors(mesh: Meshes, roi: torch.Tensor) -> torch.Tensor:
    """(V,) bool Dirichlet vertices of the full-mesh reconstruction (1.33), spec §2.4 [D]: per
    connected component with ROI vertices, the vertex farthest (BFS hops) from the ROI (lowest
    id on ties); every vertex of a component without ROI vertices (it is returned as is)."""
    topo = mesh.topology
    comp, k = topo.components, topo.n_components
    dist = ring_distance(mesh, roi)
    key = dist * (comp.numel() + 1) + (comp.numel() - torch.arange(comp.numel(), device=comp.device))
    best = torch.full((k,), -1, dtype=torch.long, device=comp.device).scatter_reduce(0, comp, key, "amax")
    out = key == best[comp]
    has_roi = torch.bincount(comp[roi], minlength=k) > 0
    return (out & (dist > 0)) | ~has_roi[comp]


def damage_patch(mesh: Meshes, center: int, rings: int, kind: str = "noise", amplitude: float = 0.5,
                 seed: int = 0) -> tuple[Meshes, torch.Tensor]:
    """A test damage of the ``rings``-ring patch ``D`` around vertex ``center``.

    ``kind="noise"``: each vertex of ``D`` moves along its normal by ``amplitude`` mean edge
    lengths times a standard normal draw (seeded). ``kind="crush"``: ``D`` is flattened onto the
    tangent plane at ``center`` and dented inwards by ``amplitude * R (1 - (r / R)^2)``, with ``r``
    the distance to ``center`` and ``R`` its maximum on ``D``.

    Returns:
        the damaged mesh and the ROI (V,) bool: ``D`` plus one ring (the rim of the damage).
    """
    from ..ops.geometry import vertex_normals

    if kind not in ("noise", "crush"):
        raise InputError(f"damage_patch: kind must be 'noise' or 'crush', got {kind!r}")
    v = mesh.verts_packed().detach()
    seed_mask = torch.zeros(v.shape[0], dtype=torch.bool, device=v.device)
    seed_mask[center] = True
    D = dilate(mesh, seed_mask, rings)
    normals = vertex_normals(v, mesh.faces_packed(), "area")
    out = v.clone()
    if kind == "noise":
        e = mesh.topology.edges
        scale = amplitude * (v[e[:, 0]] - v[e[:, 1]]).norm(dim=1).mean()
        g = torch.Generator().manual_seed(seed)
        z = torch.randn(int(D.sum()), 1, generator=g, dtype=v.dtype).to(v.device)
        out[D] = v[D] + scale * z * normals[D]
    else:
        n0, p = normals[center], v[D] - v[center]
        r = p.norm(dim=1)
        radius = r.max().clamp(min=torch.finfo(v.dtype).tiny)
        out[D] = v[D] - (p @ n0)[:, None] * n0 - (amplitude * radius * (1 - (r / radius) ** 2))[:, None] * n0
    return mesh.with_verts(out), dilate(mesh, D, 1)
