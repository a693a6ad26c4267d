"""Mesh validation: structural checks that raise at once, and a per-mesh report of defects.

Structural defects (wrong shapes, no faces, indices out of range, non-finite coordinates) make
the mesh unusable and raise :class:`~torchsurf.errors.MeshError` immediately. Geometric and
topological defects are collected in a :class:`ValidationReport` per mesh; errors among them are
raised by :meth:`ValidationReport.raise_if_invalid` unless the caller allows them by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..errors import MeshError, format_indices
from .topology import Topology

#: Problem names reported as errors (``allow=`` takes these names).
ERRORS = ("degenerate_faces", "non_manifold_edges", "non_manifold_vertices", "inconsistent_orientation")
#: Problem names reported as warnings (never raised).
WARNINGS = ("unreferenced_vertices",)
#: A face is degenerate when its area is below this fraction of the squared mean edge length.
DEGENERATE_AREA_RTOL = 1e-12


@dataclass
class Problem:
    name: str
    message: str
    indices: list[int] = field(default_factory=list)

    @property
    def is_error(self) -> bool:
        return self.name in ERRORS


@dataclass
class ValidationReport:
    """Defects of one mesh; indices are local to the mesh."""

    problems: list[Problem] = field(default_factory=list)

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.is_error]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if not p.is_error]

    @property
    def ok(self) -> bool:
        return not self.errors

    def raise_if_invalid(self, mesh_index: int | None = None, allow: tuple[str, ...] = ()) -> None:
        for p in self.errors:
            if p.name not in allow:
                raise MeshError(p.name, p.message, p.indices, mesh_index)

    def to_dict(self) -> dict:
        return {p.name: {"message": p.message, "count": len(p.indices), "indices": p.indices[:100]}
                for p in self.problems}


def check_arrays(verts: torch.Tensor, faces: torch.Tensor, mesh_index: int | None = None) -> None:
    """Raise :class:`MeshError` if ``verts`` (V, 3) / ``faces`` (F, 3) cannot form a mesh."""
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise MeshError("bad_vertices", f"vertices must have shape (V, 3), got {tuple(verts.shape)}",
                        mesh_index=mesh_index)
    if faces.ndim != 2 or faces.shape[0] == 0:
        raise MeshError("no_faces", "mesh has no faces", mesh_index=mesh_index)
    if faces.shape[1] != 3:
        raise MeshError("non_triangular_faces",
                        f"faces must be triangles (F, 3), got {faces.shape[1]} vertices per face",
                        mesh_index=mesh_index)
    if faces.dtype.is_floating_point or faces.dtype == torch.bool:
        raise MeshError("bad_faces", f"face indices must be integers, got {faces.dtype}",
                        mesh_index=mesh_index)
    lo, hi = torch.aminmax(faces)  # one pass; per-face reductions are slow on the CPU
    if int(lo) < 0 or int(hi) >= verts.shape[0]:
        bad = torch.nonzero(((faces < 0) | (faces >= verts.shape[0])).any(1)).reshape(-1)
        raise MeshError("index_out_of_range",
                        f"{bad.numel()} faces index vertices outside [0, {verts.shape[0]}): faces "
                        f"{format_indices(bad.tolist())}", bad.tolist(), mesh_index)
    if not bool(torch.isfinite(verts).all()):
        bad = torch.nonzero(~torch.isfinite(verts).all(1)).reshape(-1)
        raise MeshError("non_finite_vertices",
                        f"{bad.numel()} vertices have NaN or infinite coordinates: vertices "
                        f"{format_indices(bad.tolist())}", bad.tolist(), mesh_index)
    same = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    if bool(same.any()):
        bad = torch.nonzero(same).reshape(-1)
        raise MeshError("repeated_face_vertices",
                        f"{bad.numel()} faces repeat a vertex: faces {format_indices(bad.tolist())}",
                        bad.tolist(), mesh_index)


#: Faces per block of the area check: small enough for its temporaries to stay in cache.
FACE_CHUNK = 32768


def _double_areas(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F,) twice the area of every face, block by block, one 1-D gather per coordinate (both
    several times faster on the CPU than gathering (F, 3, 3) at once)."""
    x = verts.T.contiguous()
    out = verts.new_empty(faces.shape[0])
    for s in range(0, faces.shape[0], FACE_CHUNK):
        idx = faces[s:s + FACE_CHUNK].reshape(-1)
        p = [x[k].index_select(0, idx).view(-1, 3) for k in range(3)]
        a = [c[:, 1] - c[:, 0] for c in p]
        b = [c[:, 2] - c[:, 0] for c in p]
        cross = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        out[s:s + FACE_CHUNK] = (cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2).sqrt_()
    return out


def _edge_mesh(edges: torch.Tensor, vertex_ptr: torch.Tensor) -> torch.Tensor:
    """(E,) long: mesh of each edge."""
    return torch.searchsorted(vertex_ptr, edges[:, 0].contiguous(), right=True) - 1


def _degenerate_faces(verts: torch.Tensor, faces: torch.Tensor, edges: torch.Tensor, vertex_ptr: torch.Tensor,
                      face_ptr: torch.Tensor) -> torch.Tensor:
    """(k,) long, ascending: faces whose area is at most ``DEGENERATE_AREA_RTOL`` times their
    mesh's squared mean edge length."""
    area2 = _double_areas(verts, faces)
    lo, hi = torch.aminmax(verts, dim=0)
    # every mean edge length is at most the batch's bounding-box diagonal: only where a face
    # falls below that bound (twice over, against rounding) are the edge lengths needed
    if not bool((area2 <= 4 * DEGENERATE_AREA_RTOL * ((hi - lo) ** 2).sum()).any()):
        return torch.zeros(0, dtype=torch.long, device=faces.device)
    n_meshes = vertex_ptr.numel() - 1
    x = verts.T.contiguous()
    edge_len = sum((x[k].index_select(0, edges[:, 0]) - x[k].index_select(0, edges[:, 1])) ** 2
                   for k in range(3)).sqrt_()
    edge_mesh = _edge_mesh(edges, vertex_ptr)
    mean_len = torch.zeros(n_meshes, dtype=verts.dtype, device=verts.device).index_add_(0, edge_mesh, edge_len)
    mean_len = mean_len / torch.bincount(edge_mesh, minlength=n_meshes).clamp(min=1)
    face_mesh = torch.repeat_interleave(torch.arange(n_meshes, device=faces.device), face_ptr.diff(),
                                        output_size=faces.shape[0])
    thresh = 2 * DEGENERATE_AREA_RTOL * mean_len.index_select(0, face_mesh) ** 2
    return torch.nonzero(area2 <= thresh).reshape(-1)


def validate(verts: torch.Tensor, topo: Topology, vertex_ptr: torch.Tensor,
             face_ptr: torch.Tensor) -> list[ValidationReport]:
    """Report defects of every mesh of a packed batch (arrays already passed :func:`check_arrays`).

    Args:
        verts: (sum V, 3) packed vertices.
        topo: topology of the packed faces.
        vertex_ptr, face_ptr: (B+1,) mesh offsets.
    Returns:
        one :class:`ValidationReport` per mesh, indices local to that mesh.
    """
    faces = topo.faces
    n_meshes = vertex_ptr.numel() - 1
    found: dict[str, tuple[torch.Tensor, torch.Tensor, str]] = {}  # name -> (global idx, ptr, noun)

    found["degenerate_faces"] = (_degenerate_faces(verts.detach(), faces, topo.edges, vertex_ptr, face_ptr),
                                 face_ptr, "zero-area faces")
    found["non_manifold_edges"] = (torch.nonzero(topo.edge_face_count > 2).reshape(-1), None,
                                   "non-manifold edges (more than two faces)")
    found["non_manifold_vertices"] = (topo.non_manifold_vertices, vertex_ptr,
                                      "non-manifold vertices (more than one fan of faces)")
    paired, _, _, same = topo.edge_corner_pairs
    flipped = paired[same]
    found["inconsistent_orientation"] = (flipped[topo.edge_face_count.index_select(0, flipped) == 2], None,
                                         "edges whose two faces run the same direction (inconsistent orientation)")
    found["unreferenced_vertices"] = (torch.nonzero(~topo.is_referenced).reshape(-1), vertex_ptr,
                                      "vertices used by no face")

    reports = [ValidationReport() for _ in range(n_meshes)]
    for name, (idx, ptr, noun) in found.items():
        if idx.numel() == 0:
            continue
        if ptr is None:  # edges: local index = position among the mesh's edges
            edge_mesh = _edge_mesh(topo.edges, vertex_ptr)
            mesh = edge_mesh[idx]
            edge_ptr = torch.searchsorted(edge_mesh, torch.arange(n_meshes + 1, device=idx.device))
            local = idx - edge_ptr[mesh]
            what = "edges"
        else:
            mesh = torch.searchsorted(ptr, idx, right=True) - 1
            local = idx - ptr[mesh]
            what = "faces" if ptr is face_ptr else "vertices"
        for b in torch.unique(mesh).tolist():
            loc = local[mesh == b].tolist()
            msg = f"{len(loc)} {noun}: {what} {format_indices(loc)}"
            if name == "unreferenced_vertices":
                msg += " (drop them with Meshes.drop_unreferenced())"
            elif name in ERRORS:
                msg += f" (allow '{name}' to accept)"
            reports[b].problems.append(Problem(name, msg, loc))
    return reports
