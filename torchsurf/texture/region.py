"""The patch ``P`` of the base mesh that receives the texture (spec §7 step 1).

``P`` is given by a face mask, or by a vertex mask whose faces are those with all three corners
selected. It must be one topological disk: connected, manifold, one simple boundary loop and
Euler characteristic 1. Its boundary ``b_P`` is ordered with ``P`` on the left (the direction the
faces induce), i.e. counter-clockwise about the outward normal, like ``b_S`` on the texture.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError, MeshError
from ..structures.meshes import Meshes, check_meshes


@dataclass(frozen=True)
class Region:
    """A disk patch ``P`` of a one-mesh base batch (indices are base vertex / face ids).

    Attributes:
        faces: (F,) bool mask of ``T_P`` over the base faces.
        vertices: (n_P,) long, sorted ids of the vertices of ``P``.
        interior: (n_I,) long, sorted ids of the vertices of ``P`` not on ``b_P`` (they are
            replaced by the texture).
        loop: (n_bP,) long, ``b_P`` in face orientation, starting at its smallest id.
    """

    faces: torch.Tensor
    vertices: torch.Tensor
    interior: torch.Tensor
    loop: torch.Tensor


def _as_mask(mask, n: int, what: str) -> torch.Tensor:
    m = torch.as_tensor(mask).cpu()
    if m.dtype != torch.bool or m.shape != (n,):
        raise InputError(f"extract_region: {what} must be a ({n},) bool mask, got {m.dtype} {tuple(m.shape)}")
    return m


def selected_vertices(selection, n: int, what: str) -> torch.Tensor:
    """(n,) bool mask of a vertex selection: an (n,) bool mask (returned as is) or a 1-D tensor
    of integer vertex ids, 0-based, on the selection's device.

    Raises:
        InputError: a mask of another length, another dtype or shape, ids outside ``[0, n)``
            (``what`` names the selection in the message).
    """
    s = torch.as_tensor(selection)
    if s.dtype == torch.bool:
        if s.shape != (n,):
            raise InputError(f"{what}: a vertex mask must have one entry per vertex ({n}), got shape {tuple(s.shape)}")
        return s
    if s.is_floating_point() or s.is_complex() or s.dim() != 1:
        raise InputError(f"{what} must be a ({n},) bool vertex mask or 1-D integer vertex ids, got "
                         f"{s.dtype} {tuple(s.shape)}")
    if s.numel() and (int(s.min()) < 0 or int(s.max()) >= n):
        raise InputError(f"{what}: vertex ids must lie in [0, {n}), got [{int(s.min())}, {int(s.max())}]")
    return torch.zeros(n, dtype=torch.bool, device=s.device).index_fill(0, s.long(), True)


def extract_region(base: Meshes, vertex_mask=None, face_mask=None) -> Region:
    """Extract ``P`` from exactly one of ``vertex_mask`` (V,) or ``face_mask`` (F,) bool.

    Raises:
        InputError: bad masks, or both / neither given.
        MeshError: ``problem="region_not_disk"`` when ``P`` is empty, not connected, pinched
            (a vertex where ``b_P`` touches itself), has holes or no boundary.
    """
    check_meshes(base, "extract_region")
    if len(base) != 1:
        raise InputError(f"extract_region takes a base batch of one mesh, got {len(base)}")
    if (vertex_mask is None) == (face_mask is None):
        raise InputError("extract_region: pass exactly one of vertex_mask and face_mask")
    faces = base.faces_packed().cpu()
    n_v = base.verts_packed().shape[0]
    if vertex_mask is not None:
        sel = _as_mask(vertex_mask, n_v, "vertex_mask")[faces].all(1)
    else:
        sel = _as_mask(face_mask, faces.shape[0], "face_mask")
    if not bool(sel.any()):
        raise MeshError("region_not_disk", "the region is not a disk: it selects no faces (a vertex mask "
                        "selects the faces whose three corners it contains)")
    fp = faces[sel]
    used = torch.zeros(n_v, dtype=torch.bool)
    used[fp.reshape(-1)] = True
    vertices = torch.nonzero(used).reshape(-1)
    local = torch.full((n_v,), -1, dtype=torch.long)
    local[vertices] = torch.arange(vertices.numel())
    sub = Meshes(base.verts_packed().detach().cpu()[vertices], local[fp], validate=False)
    topo = sub.topology
    bad = [p for p in sub.reports[0].errors if p.name != "degenerate_faces"]
    if bad:
        raise MeshError("region_not_disk", f"the region is not a disk ({bad[0].name}, indices local to the "
                        f"region): {bad[0].message}")
    loops = topo.boundary_loops
    euler = vertices.numel() - topo.n_edges + fp.shape[0]
    if topo.n_components != 1 or len(loops) != 1 or euler != 1:
        raise MeshError("region_not_disk", f"the region is not a disk: it has {topo.n_components} component(s), "
                        f"{len(loops)} boundary loop(s) and Euler characteristic {euler} (a disk has 1, 1 and 1)")
    loop = vertices[loops[0]]
    interior = vertices[~topo.is_boundary_vertex]
    return Region(sel, vertices, interior, loop)


def region_from(base: Meshes, region) -> Region:
    """``region`` as a :class:`Region`: a Region is returned as is; a bool tensor of length
    ``V`` is a vertex mask, of length ``F`` a face mask (ambiguous when ``V == F``)."""
    if isinstance(region, Region):
        return region
    r = torch.as_tensor(region)
    n_v, n_f = base.verts_packed().shape[0], base.faces_packed().shape[0]
    if r.dtype != torch.bool or r.ndim != 1 or r.shape[0] not in (n_v, n_f):
        raise InputError(f"region must be a Region or a bool mask of length {n_v} (vertices) or {n_f} (faces), "
                         f"got {r.dtype} {tuple(r.shape)}")
    if n_v == n_f:
        raise InputError(f"a bool mask of length {n_v} is ambiguous (the base has as many vertices as faces); "
                         "pass extract_region(base, vertex_mask=...) or extract_region(base, face_mask=...)")
    return extract_region(base, vertex_mask=r) if r.shape[0] == n_v else extract_region(base, face_mask=r)
