"""The topology, validation and OBJ parsing of torchsurf before issue 21 (Python loops, label
propagation), kept verbatim as the reference the vectorised versions are tested against."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from torchsurf.errors import MeshError, MeshFileError, format_indices
from torchsurf.structures.validation import DEGENERATE_AREA_RTOL, ERRORS, Problem, ValidationReport

def next_corner(x: torch.Tensor) -> torch.Tensor:
    """``x[:, (c + 1) % 3]`` for per-corner data ``x`` (F, 3, ...): a roll on ``x``'s device
    (an index tensor would be copied from the host on every call)."""
    return x.roll(-1, 1)


def prev_corner(x: torch.Tensor) -> torch.Tensor:
    """``x[:, (c + 2) % 3]`` for per-corner data ``x`` (F, 3, ...)."""
    return x.roll(1, 1)


class Topology:
    """Cached connectivity of ``faces`` (F, 3) over ``n_verts`` packed vertices.

    Args:
        faces: (F, 3) long, packed vertex indices.
        n_verts: total number of vertices.
        vertex_ptr: (B+1,) long, mesh offsets into the vertices (``[0, n_verts]`` for one mesh).
    """

    def __init__(self, faces: torch.Tensor, n_verts: int, vertex_ptr: torch.Tensor | None = None):
        self.faces = faces
        self.n_verts = int(n_verts)
        self.device = faces.device
        if vertex_ptr is None:
            vertex_ptr = torch.tensor([0, self.n_verts], device=faces.device)
        self.vertex_ptr = vertex_ptr
        #: per-topology caches of the operator layer (sparsity patterns, scatter indices)
        self.cache: dict = {}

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
    def edges(self) -> torch.Tensor:
        """(E, 2) long: unique undirected edges, ``i < j``, sorted."""
        return self._edge_unique[0]

    @property
    def n_edges(self) -> int:
        return self.edges.shape[0]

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
    def face_adjacency(self) -> torch.Tensor:
        """(F, 3) long: face across the edge opposite each corner, ``-1`` on the boundary."""
        ef = self.edge_faces[self.face_edges]  # (F, 3, 2)
        me = torch.arange(self.faces.shape[0], device=self.device)[:, None]
        return torch.where(ef[..., 0] == me, ef[..., 1], ef[..., 0])

    @cached_property
    def is_boundary_edge(self) -> torch.Tensor:
        """(E,) bool."""
        return self.edge_face_count == 1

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
    def valence(self) -> torch.Tensor:
        """(V,) long: number of edges at each vertex."""
        return torch.bincount(self.edges.reshape(-1), minlength=self.n_verts)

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

    @cached_property
    def n_components(self) -> int:
        return int(self.components.max()) + 1 if self.n_verts else 0

    # ---- one-rings -----------------------------------------------------------------------
    @cached_property
    def _fans(self):
        """Order the corners around each vertex by pointer doubling.

        Corner ``(f,c)`` at vertex ``i`` spans the wedge ``j -> k`` (``j = faces[f,c+1]``,
        ``k = faces[f,c+2]``); its successor is the corner at ``i`` whose wedge starts at ``k``.
        Returns per corner its vertex, wedge ends and distance to the fan's end, and per vertex
        the corner count and whether its fan is open.
        """
        f = self.faces
        dev = f.device
        n, nc = self.n_verts, f.numel()
        vi = f.reshape(-1)
        vj = next_corner(f).reshape(-1)
        vk = prev_corner(f).reshape(-1)
        key_j = vi * n + vj
        order = torch.argsort(key_j)
        sorted_key = key_j[order]
        key_k = vi * n + vk
        pos = torch.searchsorted(sorted_key, key_k).clamp(max=max(nc - 1, 0))
        has_succ = sorted_key[pos] == key_k
        succ = torch.where(has_succ, order[pos], torch.full_like(pos, -1))
        has_pred = torch.zeros(nc, dtype=torch.bool, device=dev)
        has_pred[succ[has_succ]] = True
        corners_at = torch.bincount(vi, minlength=n)
        # Open fans start at corners without predecessor; closed fans are cut at their lowest
        # corner, which becomes the start.
        starts = ~has_pred
        open_vertex = torch.zeros(n, dtype=torch.bool, device=dev)
        open_vertex[vi[starts]] = True
        first = torch.full((n,), nc, dtype=torch.long, device=dev)
        first.scatter_reduce_(0, vi, torch.arange(nc, device=dev), reduce="amin")
        cut = (~open_vertex[vi]) & (torch.arange(nc, device=dev) == first[vi])
        starts = starts | cut
        succ = torch.where(has_succ & ~starts[succ.clamp(min=0)], succ, torch.full_like(succ, -1))
        # Distance to the fan's end by pointer doubling.
        dist = (succ >= 0).long()
        ptr = succ.clone()
        for _ in range(max(int(corners_at.max()) if n else 0, 1).bit_length() + 1):
            live = ptr >= 0
            nxt = ptr.clamp(min=0)
            dist = torch.where(live, dist + dist[nxt] * live, dist)
            ptr = torch.where(live, ptr[nxt], ptr)
        return vi, vj, vk, dist, corners_at, open_vertex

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

    @cached_property
    def one_rings(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Vertex one-rings in cyclic (counter-clockwise) order, as CSR.

        Returns:
            ptr: (V+1,) long; ring of ``i`` is ``idx[ptr[i]:ptr[i+1]]``.
            idx: (sum of ring sizes,) long neighbour indices. Interior rings are closed (last
            neighbour adjacent to the first); boundary rings run from one boundary neighbour
            to the other. Valid for manifold vertices only.
        """
        vi, vj, vk, dist, corners_at, open_vertex = self._fans
        n = self.n_verts
        size = corners_at + open_vertex.long()
        ptr = torch.zeros(n + 1, dtype=torch.long, device=self.device)
        ptr[1:] = torch.cumsum(size, 0)
        # position of a corner in its fan = corners_at - 1 - distance to the end
        position = corners_at[vi] - 1 - dist
        idx = torch.empty(int(ptr[-1]), dtype=torch.long, device=self.device)
        idx[ptr[vi] + position] = vj
        last = dist == 0
        last = last & open_vertex[vi]
        idx[ptr[vi[last]] + corners_at[vi[last]]] = vk[last]
        return ptr, idx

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


def _logical_lines(text: str):
    """(line number, line) pairs with backslash continuations joined."""
    pending, start = "", 0
    for lineno, line in enumerate(text.splitlines(), 1):
        if not pending:
            start = lineno
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        yield start, pending + line
        pending = ""
    if pending:
        yield start, pending


def _read_obj(p: Path, triangulate: bool) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    try:
        text = p.read_text(errors="strict")
    except UnicodeDecodeError as exc:
        raise MeshFileError(f"{p}: not a text OBJ file ({exc.reason} at byte {exc.start})") from None
    for lineno, line in _logical_lines(text):
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "v":
            try:
                verts.append([float(t) for t in tok[1:4]])
            except ValueError:
                raise MeshFileError(f"{p}:{lineno}: unreadable vertex line {line.strip()!r}") from None
            if len(verts[-1]) != 3:
                raise MeshFileError(f"{p}:{lineno}: vertex line has {len(verts[-1])} coordinates, "
                                    f"expected 3 (truncated file?)")
        elif tok[0] == "f":
            try:
                idx = [int(t.split("/")[0]) for t in tok[1:]]
            except ValueError:
                raise MeshFileError(f"{p}:{lineno}: unreadable face line {line.strip()!r}") from None
            if len(idx) < 3:
                raise MeshFileError(f"{p}:{lineno}: face has {len(idx)} vertices (truncated file?)")
            # OBJ is 1-based; negative indices count back from the last vertex read so far.
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            if len(idx) > 3 and not triangulate:
                raise MeshError("non_triangular_faces",
                                f"{p}:{lineno}: face with {len(idx)} vertices; pass triangulate=True "
                                f"to fan-triangulate polygons", [len(faces)])
            faces.extend([idx[0], idx[m], idx[m + 1]] for m in range(1, len(idx) - 1))
    if not verts and not faces:
        raise MeshFileError(f"{p}: no vertices or faces found; not an OBJ mesh")
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(-1, 3)
