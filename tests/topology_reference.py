"""The topology, validation and OBJ parsing of torchsurf before issue 21 (Python loops, label
propagation), kept verbatim as the reference the vectorised versions are tested against (the
Topology methods it did not change are inherited from the current class)."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from torchsurf.errors import MeshFileError, format_indices
from torchsurf.structures import io
from torchsurf.structures import topology as current
from torchsurf.structures.topology import next_corner, prev_corner
from torchsurf.structures.validation import DEGENERATE_AREA_RTOL, ERRORS, Problem, ValidationReport


class Topology(current.Topology):
    """The old connectivity: the methods that issue 21 rewrote, as they were (the others are the
    current class's, unchanged)."""

    # ---- edges ---------------------------------------------------------------------------
    @cached_property
    def _edge_unique(self):
        """One stable sort of the 3F corner-edge keys gives edges, inverse, counts and the
        corner order grouped by edge (lower face first), from which ``edge_faces`` follows."""
        f = self.faces
        i = next_corner(f)  # (F,3): ends of the edge opposite corner c
        j = prev_corner(f)
        key = (torch.minimum(i, j) * self.n_verts + torch.maximum(i, j)).reshape(-1)
        sorted_key, order = torch.sort(key, stable=True)
        first = torch.ones_like(sorted_key, dtype=torch.bool)
        first[1:] = sorted_key[1:] != sorted_key[:-1]
        edge_of_sorted = torch.cumsum(first, 0) - 1
        inverse = torch.empty_like(edge_of_sorted)
        inverse[order] = edge_of_sorted
        uniq = sorted_key[first]
        start = torch.nonzero(first).reshape(-1)
        counts = torch.diff(start, append=start.new_tensor([key.numel()]))
        edges = torch.stack([uniq // self.n_verts, uniq % self.n_verts], dim=1)
        return edges, inverse.reshape(-1, 3), counts, order, start

    @cached_property
    def face_edges(self) -> torch.Tensor:
        """(F, 3) long: index of the edge opposite each corner."""
        return self._edge_unique[1]

    @cached_property
    def edge_face_count(self) -> torch.Tensor:
        """(E,) long: number of faces incident to each edge (1 boundary, 2 interior)."""
        return self._edge_unique[2]

    @cached_property
    def edge_faces(self) -> torch.Tensor:
        """(E, 2) long: incident faces, lower face index first, ``-1`` where absent.

        Only the first two incidences are kept; non-manifold edges are rejected by validation.
        """
        _, _, counts, order, start = self._edge_unique
        face_of = order // 3
        out = torch.full((self.n_edges, 2), -1, dtype=torch.long, device=self.device)
        out[:, 0] = face_of[start]
        two = counts >= 2
        out[two, 1] = face_of[start[two] + 1]
        return out

    @cached_property
    def is_boundary_vertex(self) -> torch.Tensor:
        """(V,) bool: vertex on at least one boundary edge."""
        out = torch.zeros(self.n_verts, dtype=torch.bool, device=self.device)
        out[self.edges[self.is_boundary_edge].reshape(-1)] = True
        return out

    @cached_property
    def halfedge_slot(self) -> torch.Tensor:
        """(F, 3) long: half-edge slot (``2e`` or ``2e+1``) of ``faces[f,c] -> faces[f,c+1]``.

        That half-edge is opposite corner ``c+2``; see the module conventions.
        """
        e = prev_corner(self.face_edges)  # edge opposite corner c+2 = (c, c+1)
        return 2 * e + (self.faces != self.edges[e, 0]).long()

    # ---- vertices ------------------------------------------------------------------------

    @cached_property
    def is_referenced(self) -> torch.Tensor:
        """(V,) bool: vertex used by at least one face."""
        out = torch.zeros(self.n_verts, dtype=torch.bool, device=self.device)
        out[self.faces.reshape(-1)] = True
        return out

    @cached_property
    def components(self) -> torch.Tensor:
        """(V,) long: connected-component label (global over the batch, ordered by mesh); labelled
        on the host by scipy's ``connected_components`` and returned on the faces' device."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        e = self.edges.cpu().numpy()
        g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(self.n_verts,) * 2)
        _, labels = connected_components(g, directed=False)
        return torch.as_tensor(labels, dtype=torch.long, device=self.device)

    # ---- one-rings -----------------------------------------------------------------------

    @cached_property
    def non_manifold_vertices(self) -> torch.Tensor:
        """(k,) long: vertices whose faces form more than one fan (bow-ties, touching cones).

        Orientation-free: corners at a vertex are linked across every shared interior edge and
        the linked groups are counted by min-label propagation.
        """
        f, ef, e = self.faces, self.edge_faces, self.edges
        inner = ef[:, 1] >= 0
        fa, fb, ends = ef[inner, 0], ef[inner, 1], e[inner]
        links = []
        for end in (ends[:, 0], ends[:, 1]):
            ca = 3 * fa + (f[fa] == end[:, None]).long().argmax(1)
            cb = 3 * fb + (f[fb] == end[:, None]).long().argmax(1)
            links.append(torch.stack([ca, cb]))
        src, dst = torch.cat(links, 1)
        src, dst = torch.cat([src, dst]), torch.cat([dst, src])
        label = torch.arange(f.numel(), device=self.device)
        while True:
            new = label.scatter_reduce(0, dst, label[src], reduce="amin")
            if torch.equal(new, label):
                break
            label = new
        roots = label == torch.arange(f.numel(), device=self.device)
        fans = torch.bincount(f.reshape(-1)[roots], minlength=self.n_verts)
        return torch.nonzero(fans > 1).reshape(-1)

    # ---- boundary loops ------------------------------------------------------------------
    @cached_property
    def boundary_loops(self) -> list[torch.Tensor]:
        """Boundary loops as ordered vertex-index tensors, each following the face orientation
        (the mesh lies to the left when walking the loop on an outward-oriented surface).

        Loops are listed by mesh, then by their smallest vertex. Valid for manifold meshes. The
        walk runs on the host; the loops are on the faces' device.
        """
        f = self.faces
        slot = self.halfedge_slot.reshape(-1)
        boundary = self.is_boundary_edge[slot // 2]
        origin = f.reshape(-1)[boundary].cpu().numpy()
        target = next_corner(f).reshape(-1)[boundary].cpu().numpy()
        nxt = dict(zip(origin.tolist(), target.tolist()))
        loops, seen = [], set()
        for start in sorted(nxt):
            if start in seen:
                continue
            loop, v = [], start
            while v not in seen and v in nxt:
                seen.add(v)
                loop.append(v)
                v = nxt[v]
            loops.append(torch.tensor(loop, dtype=torch.long, device=self.device))
        return loops


def validate(verts: torch.Tensor, topo, vertex_ptr: torch.Tensor,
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

    f = verts[faces].detach()
    area2 = torch.linalg.cross(f[:, 1] - f[:, 0], f[:, 2] - f[:, 0]).norm(dim=1)
    e = topo.edges
    edge_len = (verts[e[:, 0]] - verts[e[:, 1]]).detach().norm(dim=1)
    edge_mesh = torch.searchsorted(vertex_ptr, e[:, 0].contiguous(), right=True) - 1
    mean_len = torch.zeros(n_meshes, dtype=verts.dtype, device=verts.device).index_add_(0, edge_mesh, edge_len)
    mean_len = mean_len / torch.bincount(edge_mesh, minlength=n_meshes).clamp(min=1)
    face_mesh = torch.searchsorted(face_ptr, torch.arange(faces.shape[0], device=faces.device), right=True) - 1
    thresh = 2 * DEGENERATE_AREA_RTOL * mean_len[face_mesh] ** 2
    found["degenerate_faces"] = (torch.nonzero(area2 <= thresh).reshape(-1), face_ptr, "zero-area faces")

    found["non_manifold_edges"] = (torch.nonzero(topo.edge_face_count > 2).reshape(-1), None,
                                   "non-manifold edges (more than two faces)")
    found["non_manifold_vertices"] = (topo.non_manifold_vertices, vertex_ptr,
                                      "non-manifold vertices (more than one fan of faces)")

    n = topo.n_verts
    directed = (faces * n + faces[:, [1, 2, 0]]).reshape(-1)
    uniq, counts = torch.unique(directed, return_counts=True)
    dup = uniq[counts > 1]
    dup_lo = torch.minimum(dup // n, dup % n)
    dup_hi = torch.maximum(dup // n, dup % n)
    edge_idx = torch.searchsorted(e[:, 0] * n + e[:, 1], dup_lo * n + dup_hi)
    edge_idx = edge_idx[topo.edge_face_count[edge_idx] == 2]
    found["inconsistent_orientation"] = (edge_idx, None,
                                         "edges whose two faces run the same direction (inconsistent orientation)")
    found["unreferenced_vertices"] = (torch.nonzero(~topo.is_referenced).reshape(-1), vertex_ptr,
                                      "vertices used by no face")

    reports = [ValidationReport() for _ in range(n_meshes)]
    for name, (idx, ptr, noun) in found.items():
        if idx.numel() == 0:
            continue
        if ptr is None:  # edges: local index = position among the mesh's edges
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


def _read_obj(p: Path, triangulate: bool) -> tuple[np.ndarray, np.ndarray]:
    """The old OBJ reader: decode the whole file, then the line-by-line parser (which the
    vectorised reader keeps as its fallback)."""
    try:
        text = p.read_text(errors="strict")
    except UnicodeDecodeError as exc:
        raise MeshFileError(f"{p}: not a text OBJ file ({exc.reason} at byte {exc.start})") from None
    return io._read_obj_lines(p, text, triangulate)
