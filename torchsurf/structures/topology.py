"""Combinatorial topology of a packed triangle-mesh batch.

Everything here depends on the faces only, is computed once with vectorised torch ops on the
faces' device (no Python loop over faces, edges or vertices), and is cached by
:class:`Topology`; the connected components are labelled on the host by scipy, once per
topology. Indices are *packed* (global over the batch): mesh ``b`` owns vertices
``vertex_ptr[b]:vertex_ptr[b+1]``, so every per-element array below is automatically grouped by
mesh and every operator built from it is block-diagonal.

Conventions:
    * corner ``c`` of face ``f`` is ``faces[f, c]``, flat corner index ``3 f + c``; the edge
      *opposite* corner ``c`` joins ``faces[f, c+1]`` and ``faces[f, c+2]`` (indices mod 3) and
      runs ``faces[f, c+1] -> faces[f, c+2]`` in that face;
    * ``edges`` are unique undirected ``(i, j)`` with ``i < j``, sorted lexicographically;
    * half-edge slot ``2e`` is ``edges[e,0] -> edges[e,1]``, slot ``2e+1`` the reverse.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import torch

from ..errors import MeshError, format_indices

#: Fans with more corners than this are checked by pointer doubling instead of a walk, so a
#: vertex of huge valence costs log(valence) vectorised steps, not valence steps.
WALK_MAX_CORNERS = 32


def next_corner(x: torch.Tensor) -> torch.Tensor:
    """``x[:, (c + 1) % 3]`` for per-corner data ``x`` (F, 3, ...): a roll on ``x``'s device
    (an index tensor would be copied from the host on every call)."""
    return x.roll(-1, 1)


def prev_corner(x: torch.Tensor) -> torch.Tensor:
    """``x[:, (c + 2) % 3]`` for per-corner data ``x`` (F, 3, ...)."""
    return x.roll(1, 1)


def _other_corners(k: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat corner indices ``3f + (c+1)%3`` and ``3f + (c+2)%3`` of flat corners ``k = 3f + c``."""
    # k // 3 by a multiply-shift, exact below 2**31: integer division is slower on the CPU
    f = (k * 2863311531) >> 33 if k.numel() and int(k.max()) < 2**31 else k // 3
    c = k - 3 * f
    return (c == 2).long().mul_(-3).add_(k).add_(1), (c == 0).long().mul_(3).add_(k).sub_(1)


def _stable_key_order(lo: torch.Tensor, hi: torch.Tensor, n: int) -> torch.Tensor:
    """(N,) long: the stable ascending order of the keys ``(lo, hi)`` (N,) in ``[0, n)``."""
    count = lo.numel()
    if lo.device.type != "cpu" or max(count, n) >= 2**31:
        return torch.sort(lo.long() * n + hi, stable=True)[1]
    from scipy.sparse import csr_matrix

    # LSD radix sort: a stable counting sort by hi, then one by lo, each scipy's CSR-to-CSC
    # conversion (in C) of a matrix with one entry per row: 0.07 s for 3.9M keys against 0.16 s
    # for torch's stable sort of lo * n + hi
    rows = np.arange(count + 1, dtype=np.int32)
    by_hi = csr_matrix((rows[:-1], hi.to(torch.int32).numpy(), rows), shape=(count, n)).tocsc().indices
    lo_by_hi = lo.to(torch.int32).numpy()[by_hi]
    return torch.from_numpy(csr_matrix((by_hi, lo_by_hi, rows), shape=(count, n)).tocsc().data).long()


def _doubling_min(key: torch.Tensor, succ: torch.Tensor, steps: int) -> torch.Tensor:
    """Min of ``key`` over the next ``2**steps`` elements of each chain of ``succ`` (a chain's
    end points to itself): the chain minimum once ``2**steps`` covers the longest chain."""
    for _ in range(steps):
        key = torch.minimum(key, key.index_select(0, succ))
        succ = succ.index_select(0, succ)
    return key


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
        """One stable sort of the 3F corner-edge keys gives the edges, their face counts and the
        corners grouped by edge (``order``, lower face first; edge ``e``'s run starts at
        ``start[e]``); ``descending`` (3F,) bool: the edge opposite each corner runs from its larger
        vertex in that face."""
        f = self.faces
        n = self.n_verts
        dtype = torch.int32 if n < 2**31 else torch.long  # half the memory traffic
        lo, hi = torch.empty_like(f, dtype=dtype), torch.empty_like(f, dtype=dtype)
        descending = torch.empty_like(f, dtype=torch.bool)
        for c in range(3):  # column by column: temporaries of F, not 3F, entries
            i, j = f[:, (c + 1) % 3], f[:, (c + 2) % 3]  # ends of the edge opposite corner c
            torch.minimum(i, j, out=lo[:, c])
            torch.maximum(i, j, out=hi[:, c])
            torch.gt(i, j, out=descending[:, c])
        lo, hi = lo.view(-1), hi.view(-1)
        order = _stable_key_order(lo, hi, n)
        lo, hi = lo.index_select(0, order), hi.index_select(0, order)
        first = torch.ones_like(lo, dtype=torch.bool)
        torch.ne(lo[1:], lo[:-1], out=first[1:])
        first[1:] |= hi[1:] != hi[:-1]
        start = torch.nonzero(first).reshape(-1)
        counts = torch.diff(start, append=start.new_tensor([lo.numel()]))
        edges = torch.stack([lo.index_select(0, start), hi.index_select(0, start)], dim=1).long()
        return edges, counts, order, start, descending.reshape(-1)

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
        _, _, order, start, _ = self._edge_unique
        first = torch.zeros_like(order, dtype=torch.bool).index_fill_(0, start, True)
        return torch.empty_like(order).scatter_(0, order, torch.cumsum(first, 0).sub_(1)).view(-1, 3)

    @cached_property
    def edge_face_count(self) -> torch.Tensor:
        """(E,) long: number of faces incident to each edge (1 boundary, 2 interior)."""
        return self._edge_unique[1]

    @cached_property
    def edge_corner_pairs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The edges with at least two faces and, per such edge, the flat corners ``3f + c``
        opposite it in its two lowest faces.

        Returns:
            edge: (E2,) long edge indices, ascending; first, second: (E2,) long flat corners
            (face of ``first`` < face of ``second``); same: (E2,) bool, the two faces run the
            edge in the same direction (their orientations disagree).
        """
        _, counts, order, start, descending = self._edge_unique
        edge = torch.nonzero(counts >= 2).reshape(-1)
        s = start.index_select(0, edge)
        first, second = order.index_select(0, s), order.index_select(0, s + 1)
        same = descending.index_select(0, first) == descending.index_select(0, second)
        return edge, first, second, same

    @cached_property
    def edge_faces(self) -> torch.Tensor:
        """(E, 2) long: incident faces, lower face index first, ``-1`` where absent.

        Only the first two incidences are kept; non-manifold edges are rejected by validation.
        """
        _, _, order, start, _ = self._edge_unique
        edge, _, second, _ = self.edge_corner_pairs
        out = torch.full((self.n_edges, 2), -1, dtype=torch.long, device=self.device)
        out[:, 0] = order.index_select(0, start) // 3
        out[:, 1].index_copy_(0, edge, second // 3)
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
        return out.index_fill_(0, self.edges[self.is_boundary_edge].reshape(-1), True)

    @cached_property
    def halfedge_slot(self) -> torch.Tensor:
        """(F, 3) long: half-edge slot (``2e`` or ``2e+1``) of ``faces[f,c] -> faces[f,c+1]``.

        That half-edge is opposite corner ``c+2``; see the module conventions.
        """
        # edge opposite corner c+2 = (c, c+1); slot 2e+1 when it runs from the larger vertex
        return 2 * prev_corner(self.face_edges) + (self.faces > next_corner(self.faces)).long()

    # ---- vertices ------------------------------------------------------------------------
    @cached_property
    def valence(self) -> torch.Tensor:
        """(V,) long: number of edges at each vertex."""
        return torch.bincount(self.edges.reshape(-1), minlength=self.n_verts)

    @cached_property
    def is_referenced(self) -> torch.Tensor:
        """(V,) bool: vertex used by at least one face."""
        out = torch.zeros(self.n_verts, dtype=torch.bool, device=self.device)
        return out.index_fill_(0, self.faces.reshape(-1), True)

    @cached_property
    def components(self) -> torch.Tensor:
        """(V,) long: connected-component label (global over the batch, ordered by mesh); labelled
        on the host by scipy's ``connected_components`` and returned on the faces' device."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import connected_components

        e = self.edges.cpu().numpy()
        # the sorted edges are already the CSR of the upper triangle; undirected labelling
        # reads it both ways
        indptr = np.zeros(self.n_verts + 1, dtype=np.int64)
        np.cumsum(np.bincount(e[:, 0], minlength=self.n_verts), out=indptr[1:])
        g = csr_matrix((np.ones(len(e), dtype=np.int8), e[:, 1], indptr), shape=(self.n_verts,) * 2)
        _, labels = connected_components(g, directed=False)
        return torch.as_tensor(labels, dtype=torch.long, device=self.device)

    @cached_property
    def n_components(self) -> int:
        return int(self.components.max()) + 1 if self.n_verts else 0

    # ---- fans (orientation-free) ---------------------------------------------------------
    def _dart_successors(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Successor of every dart, the step of an orientation-free walk around a vertex.

        Dart ``2q + t`` leaves the corner at endpoint ``t`` (0: ``faces[f, d+1]``, 1:
        ``faces[f, d+2]``) of the edge opposite flat corner ``q = 3f + d``, crossing that edge.
        Its successor stands at the same vertex in the face across (the edge's two lowest faces
        are paired, as in :attr:`edge_faces`) and leaves through that face's other edge at the
        vertex; a dart crossing a boundary edge, or a third face of a non-manifold edge, has
        no successor and points to itself. The darts of a vertex thus form one chain or cycle
        per fan, walked in either direction.

        Returns:
            succ: (6F,) long; paired: (3F,) bool, the edge opposite the corner has a face across.
        """
        nc = self.faces.numel()
        _, first, second, same = self.edge_corner_pairs
        dtype = torch.int32 if 2 * nc < 2**31 else torch.long  # half the memory traffic
        succ = torch.arange(2 * nc, dtype=dtype, device=self.device)
        same = same.to(dtype)
        for q, p in ((first, second), (second, first)):
            p_next, p_prev = _other_corners(p)
            # endpoint 0 of q is endpoint 0 of p when both faces run the edge the same way; the
            # vertex at endpoint 0 in p leaves through the edge opposite p+2 (endpoint 1 there),
            # at endpoint 1 through the edge opposite p+1 (endpoint 0 there)
            at0, at1 = (2 * p_prev + 1).to(dtype), (2 * p_next).to(dtype)
            flip = same * (at0 - at1)  # selects by arithmetic: torch.where is slow on the CPU
            succ.index_copy_(0, 2 * q, at1 + flip)
            succ.index_copy_(0, 2 * q + 1, at0 - flip)
        paired = torch.zeros(nc, dtype=torch.bool, device=self.device)
        paired.index_fill_(0, first, True).index_fill_(0, second, True)
        return succ, paired

    def _dart_walk_starts(self, succ: torch.Tensor, paired: torch.Tensor) -> torch.Tensor:
        """(V,) the dart each vertex's walk starts from: at a fan's end where the vertex has
        one (a corner beside an edge with no face across), leading away from it."""
        corner_vertex = self.faces.reshape(-1)
        start = torch.zeros(self.n_verts, dtype=torch.long, device=self.device)
        start.index_copy_(0, corner_vertex, torch.arange(corner_vertex.numel(), device=self.device))
        q = torch.nonzero(~paired).reshape(-1)
        ends = torch.cat(_other_corners(q))
        start.index_copy_(0, corner_vertex.index_select(0, ends), ends)
        k_next, k_prev = _other_corners(start)
        # the darts at corner k cross the edges opposite k+1 (endpoint 1 there) and k+2
        # (endpoint 0); from an end, walk away from it, so the walk covers the corner's fan
        open_a = (~paired.index_select(0, k_next)).long()
        return (2 * k_next + 1 + open_a * (2 * k_prev - 2 * k_next - 1)).to(succ.dtype)

    def _oriented_walk(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The walk around each vertex along consistently oriented faces, in half the memory
        of the darts (no paired edge may run the same way in both its faces).

        The walk leaves corner ``k`` through the edge opposite ``next(k)``, its *exit*; in the
        face across, opposite corner ``p``, it arrives at ``next(p)``, whose exit is
        ``prev(p)``. An exit with no face across ends the walk and points to itself.

        Returns:
            succ: (3F,) the next exit of every exit; start: (V,) each vertex's first exit, on
            a fan whose first corner follows an edge with no face across where it has one.
        """
        f = self.faces
        _, first, second, _ = self.edge_corner_pairs
        dtype = torch.int32 if f.numel() < 2**31 else torch.long
        ar = torch.arange(f.numel(), dtype=dtype, device=self.device)
        nxt, prv = (ar.view(-1, 3).roll(r, 1).reshape(-1) for r in (-1, 1))
        succ = ar.clone()
        succ.index_copy_(0, first, prv.index_select(0, second))
        succ.index_copy_(0, second, prv.index_select(0, first))
        corner_vertex = f.reshape(-1)
        start = torch.zeros(self.n_verts, dtype=dtype, device=self.device)
        start.index_copy_(0, corner_vertex, nxt)
        # the corner after an open exit q is a fan's first: its exit is prev(q)
        q = torch.nonzero(succ == ar).reshape(-1)
        start.index_copy_(0, corner_vertex.index_select(0, nxt.index_select(0, q).long()), prv.index_select(0, q))
        return succ, start

    @cached_property
    def non_manifold_vertices(self) -> torch.Tensor:
        """(k,) long, ascending: vertices whose faces form more than one fan (bow-ties, touching
        cones).

        Orientation-free: corners at a vertex are linked across every shared edge (its two
        lowest faces) and a vertex is manifold when its corners form one linked group. Each
        vertex walks from one corner (a fan's end where it has one): along the orientation
        where it is consistent (:meth:`_oriented_walk`), else by darts; fans with more than
        :data:`WALK_MAX_CORNERS` corners are counted by pointer doubling instead.
        """
        dev, n = self.device, self.n_verts
        corners_at = torch.bincount(self.faces.reshape(-1), minlength=n)
        big = corners_at > WALK_MAX_CORNERS
        has_big = bool(big.any())
        if has_big or bool(self.edge_corner_pairs[3].any()):
            succ, paired = self._dart_successors()
            start = self._dart_walk_starts(succ, paired)
        else:
            succ, start = self._oriented_walk()
        walk = torch.nonzero((corners_at > 0) & (corners_at <= WALK_MAX_CORNERS)).reshape(-1)
        s = start.index_select(0, walk)
        size = torch.ones_like(walk)  # corners met so far on the start's fan
        x, live = s, None  # live: positions in walk still walking (None: all)
        for _ in range(WALK_MAX_CORNERS):
            y = succ.index_select(0, x)
            moving = (y != x) & (y != s)  # neither a fan's end nor back at the start
            if live is None:
                size += moving
                x = x + moving * (y - x)  # walkers that stopped stay put
                if int(moving.sum()) * 2 < moving.numel():  # most have stopped: compact
                    live = torch.nonzero(moving).reshape(-1)
                    x, s = x.index_select(0, live), s.index_select(0, live)
            else:
                size.index_add_(0, live, moving.long())
                keep = torch.nonzero(moving).reshape(-1)
                live, x, s = live.index_select(0, keep), y.index_select(0, keep), s.index_select(0, keep)
            if not x.numel():
                break
        bad = torch.zeros(n, dtype=torch.bool, device=dev)
        bad.index_copy_(0, walk, size < corners_at.index_select(0, walk))
        if has_big:
            bad |= self._fans_by_doubling(succ, big, corners_at) > 1
        return torch.nonzero(bad).reshape(-1)

    def _fans_by_doubling(self, succ: torch.Tensor, big: torch.Tensor, corners_at: torch.Tensor) -> torch.Tensor:
        """(V,) long: number of fans at each vertex of the mask ``big`` (0 elsewhere), by
        pointer doubling over the darts of those vertices only (a chain never leaves its vertex)."""
        f = self.faces
        n, dev = self.n_verts, self.device
        dart_vertex = torch.stack([next_corner(f).reshape(-1), prev_corner(f).reshape(-1)], 1).reshape(-1)
        sel = torch.nonzero(big.index_select(0, dart_vertex)).reshape(-1)
        local = torch.full(succ.shape, -1, dtype=torch.long, device=dev)
        local.index_copy_(0, sel, torch.arange(sel.numel(), device=dev))
        q_next, q_prev = _other_corners(sel // 2)
        corner = torch.where(sel % 2 == 0, q_next, q_prev)  # the corner each dart leaves
        steps = int(corners_at[big].max()).bit_length()  # 2**steps > the longest chain
        label = _doubling_min(corner, local.index_select(0, succ.index_select(0, sel)), steps)
        # a corner's fan: the two chains leaving it (each covers one side of an open fan)
        k = corner[sel % 2 == 0]  # every corner of the subset once
        c_next, c_prev = _other_corners(k)
        lab = torch.minimum(label.index_select(0, local.index_select(0, 2 * c_next + 1)),
                            label.index_select(0, local.index_select(0, 2 * c_prev)))
        roots = k[lab == k]
        return torch.bincount(f.reshape(-1).index_select(0, roots), minlength=n)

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

        Loops are listed by mesh, then by their smallest vertex, and start there. Where the
        orientation is inconsistent the loop leaves its first vertex along the face of its first
        edge, or towards the smaller neighbour if that does not decide. Vectorised: the loops
        are the cycles of the walk along boundary edges, ordered by pointer doubling.

        Raises:
            MeshError: a vertex where more than two boundary edges meet (non-manifold; loops are
                undefined there).
        """
        n, dev = self.n_verts, self.device
        be = torch.nonzero(self.is_boundary_edge).reshape(-1)
        nb = be.numel()
        if nb == 0:
            return []
        u = self.edges[:, 0].index_select(0, be)
        w = self.edges[:, 1].index_select(0, be)
        # dart d < nb walks boundary edge d from u to w, dart nb + d back
        origin, target = torch.cat([u, w]), torch.cat([w, u])
        degree = torch.bincount(origin, minlength=n)
        bad = torch.nonzero((degree != 0) & (degree != 2)).reshape(-1)
        if bad.numel():
            raise MeshError("non_manifold_vertices",
                            f"boundary loops are undefined where more than two boundary edges meet: "
                            f"{bad.numel()} vertices {format_indices(bad.tolist())}", bad.tolist())
        neighbours = torch.zeros(n, dtype=torch.long, device=dev).index_add_(0, origin, target)  # sum of two
        keys = u * n + w  # ascending: the edges are sorted

        def dart(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
            pos = torch.searchsorted(keys, torch.minimum(a, b) * n + torch.maximum(a, b))
            return torch.where(a < b, pos, pos + nb)

        succ = dart(target, neighbours.index_select(0, target) - origin)
        _, _, order, start, _ = self._edge_unique
        corner = order.index_select(0, start.index_select(0, be))  # opposite the edge, in its one face
        forward = next_corner(self.faces).reshape(-1).index_select(0, corner) == u
        along = torch.cat([forward, ~forward])  # the dart runs as its face does
        steps = (2 * nb).bit_length()  # 2**steps > any cycle's length
        ids = torch.arange(2 * nb, device=dev)
        root = _doubling_min(origin * (2 * nb) + ids, succ, steps) % (2 * nb)  # dart from the smallest vertex
        # each loop is two dart cycles, one per direction: keep the one its root chooses
        r_origin, r_target = origin.index_select(0, root), target.index_select(0, root)
        other = neighbours.index_select(0, r_origin) - r_target
        twin = dart(r_origin, other)
        r_along, t_along = along.index_select(0, root), along.index_select(0, twin)
        keep = torch.where(r_along != t_along, r_along, r_target < other)
        # rank along the cycle: distance to the dart before the root, by list ranking
        p = torch.where(succ == root, ids, succ)
        dist = (p != ids).long()
        for _ in range(steps):
            dist = dist + dist.index_select(0, p)
            p = p.index_select(0, p)
        rank = dist.index_select(0, root) - dist
        kept = torch.nonzero(keep).reshape(-1)
        first = r_origin.index_select(0, kept)
        perm = torch.argsort(first * (2 * nb) + rank.index_select(0, kept))
        _, sizes = torch.unique_consecutive(first.index_select(0, perm), return_counts=True)
        return list(torch.split(origin.index_select(0, kept.index_select(0, perm)), sizes.tolist()))
