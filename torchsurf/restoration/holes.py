"""Hole filling pre-processing (thesis ch. 2, spec §3 "Smooth hole filling"; pitfalls 11, 13).

:func:`close_holes` closes boundary loops with patches that have interior vertices, after
Liepa (2003, thesis ref. [74]):

1. minimum-weight triangulation of each loop by dynamic programming (weight: the largest
   dihedral angle, then the area), or ear clipping for loops longer than :data:`DP_MAX_LOOP`;
2. refinement to the density of the surrounding mesh: centroid splits where a triangle is too
   large for the local edge length, with Delaunay-like edge flips after each round;
3. fairing: the new vertices solve a bi-Laplacian (or harmonic) system with every original
   vertex fixed, so the fill joins the surrounding surface smoothly.

:func:`cut_hole` removes a ball of faces to make test holes and returns the removed
sub-surface; :func:`~torchsurf.restoration.metrics.point_surface_distance` measures a fill against it.

Conventions: one mesh per call (a batch of one), float64 geometry computed on the CPU and
returned on the input's device; original vertices and faces keep their indices, new ones are
appended. A boundary loop runs with the mesh on its left (outward surface), so every patch face
contains a loop edge reversed.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch

from ..errors import InputError, MeshError
from ..linalg import to_scipy
from ..ops.laplacian import cotmatrix, laplacian
from ..ops.mass import vertex_areas
from ..structures.meshes import Meshes, check_meshes
from ..structures.topology import Topology

#: Loops with more vertices than this are triangulated by ear clipping instead of the O(n^3)
#: dynamic programme (about 1 s and a few MB at this size on one CPU core; 4-5 s at 500).
DP_MAX_LOOP = 300
#: Liepa's density factor: a triangle is split when its centroid is farther than
#: ``scale / DENSITY`` from each corner.
DENSITY = math.sqrt(2.0)
#: Cap on refinement rounds (each one splits every too-large triangle into three).
MAX_ROUNDS = 30
#: Fairing operators offered by :func:`close_holes`.
FAIRINGS = ("bilaplacian", "harmonic")
WEIGHTS = ("uniform", "cotan")
#: Dihedral weight given to a (near) zero-area candidate triangle: worse than any real angle.
_DEGENERATE_ANGLE = 2 * math.pi
_TOPOLOGY_ERRORS = ("non_manifold_edges", "non_manifold_vertices", "inconsistent_orientation")


@dataclass(frozen=True)
class HoleFilling:
    """Result of :func:`close_holes`.

    Attributes:
        meshes: the filled mesh (batch of one, ``V_new`` vertices, ``F_new`` faces): the input's
            vertices and faces first, in their order, then the patch vertices and faces.
        patch_vertices: (V_new,) bool, True on the new interior vertices of the patches.
            ``M_V = ~patch_vertices`` is spec §3 step 2's minimal fidelity mask (only the fill
            moves freely).
        patch_faces: (F_new,) bool, True on patch faces.
        loops: the filled boundary loops, each (n_i,) long vertex indices (the same in input and
            output), in the input's orientation.
        damaged_vertices: (V_new,) bool, the patch vertices plus the filled loops' vertices: the
            region ``S_D``. ``M_V = ~damaged_vertices`` also frees the hole's rim so the join can
            bend; force ``M_E = 0`` on ``damaged_edges(meshes, damaged_vertices)`` (spec §3 step 3).
    """

    meshes: Meshes
    patch_vertices: torch.Tensor
    patch_faces: torch.Tensor
    loops: list[torch.Tensor]
    damaged_vertices: torch.Tensor


@dataclass(frozen=True)
class CutHole:
    """Result of :func:`cut_hole`.

    Attributes:
        meshes: the mesh with the hole (batch of one), vertices no face uses dropped.
        vertex_index: (V_out,) long, input index of each output vertex.
        removed_face_mask: (F_in,) bool, the input faces that were removed.
        removed_verts: (R, 3) vertices of the removed sub-surface (including the hole's rim).
        removed_faces: (F_r, 3) long faces of the removed sub-surface, indexing ``removed_verts``.
        removed_vertex_index: (R,) long, input index of each removed-surface vertex.
        loops: indices into ``meshes.topology.boundary_loops`` of the loops the cut opened (or
            changed, where it reached an existing border).
    """

    meshes: Meshes
    vertex_index: torch.Tensor
    removed_face_mask: torch.Tensor
    removed_verts: torch.Tensor
    removed_faces: torch.Tensor
    removed_vertex_index: torch.Tensor
    loops: list[int]


# ---- input checks ------------------------------------------------------------------------
def check_single_manifold(mesh: Meshes, where: str) -> None:
    """Raise unless ``mesh`` is one manifold, consistently oriented mesh.

    Raises:
        InputError: not a :class:`Meshes`, or a batch of more than one mesh.
        MeshError: non-manifold edges or vertices, or inconsistent orientation (boundary loops
            and patch orientation are undefined there; spec pitfall 18).
    """
    check_meshes(mesh, where)
    if len(mesh) != 1:
        raise InputError(f"{where} takes one mesh, got a batch of {len(mesh)}; index it (meshes[b])")
    for p in mesh.reports[0].errors:
        if p.name in _TOPOLOGY_ERRORS:
            raise MeshError(p.name, f"{where}: {p.message}", p.indices)


def _select_loops(topo: Topology, verts: np.ndarray, loops, keep_longest_open: bool) -> list[torch.Tensor]:
    found = topo.boundary_loops
    if loops is not None and keep_longest_open:
        raise InputError("pass either loops or keep_longest_open, not both")
    if loops is None:
        chosen = list(range(len(found)))
        if keep_longest_open and found:
            chosen.remove(int(np.argmax([_loop_length(verts, lp.cpu().numpy()) for lp in found])))
        return [found[i] for i in chosen]
    chosen = [int(i) for i in loops]
    bad = [i for i in chosen if not 0 <= i < len(found)]
    if bad:
        raise InputError(f"loops {bad} do not exist: the mesh has {len(found)} boundary loops")
    if len(set(chosen)) != len(chosen):
        raise InputError(f"loops {chosen} repeat a loop")
    return [found[i] for i in chosen]


def _loop_length(verts: np.ndarray, loop: np.ndarray) -> float:
    p = verts[loop]
    return float(np.linalg.norm(np.roll(p, -1, 0) - p, axis=1).sum())


# ---- small geometry helpers --------------------------------------------------------------
def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return x / np.maximum(n, np.finfo(x.dtype).tiny)


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle between unit vectors (zero vectors give pi/2)."""
    return np.arccos(np.clip((u * v).sum(-1), -1.0, 1.0))


def _vertex_scale(verts: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(V,) mean length of the edges at each vertex (Liepa's scale attribute sigma)."""
    length = np.linalg.norm(verts[edges[:, 0]] - verts[edges[:, 1]], axis=1)
    total = np.bincount(edges.ravel(), np.repeat(length, 2), minlength=len(verts))
    return total / np.maximum(np.bincount(edges.ravel(), minlength=len(verts)), 1)


def _halfedge_faces(faces: np.ndarray, n_verts: int, origin: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Index of the face containing each half-edge ``origin -> target`` (all must exist)."""
    key = (faces * n_verts + np.roll(faces, -1, 1)).ravel()
    order = np.argsort(key)
    pos = np.searchsorted(key[order], origin * n_verts + target)
    return order[pos] // 3


# ---- 1. triangulation of a loop ----------------------------------------------------------
def _triangulate_dp(pos: np.ndarray, rim: np.ndarray, forbidden: set) -> np.ndarray:
    """Liepa's minimum-weight triangulation of the polygon ``pos`` (n, 3).

    A triangulation weighs (largest dihedral angle between adjacent triangles, including the
    rim faces across the loop edges; total area), compared lexicographically. One sweep per
    sub-polygon size, vectorised over the sub-polygons and their apex choices: O(n^3) work.

    Args:
        pos: (n, 3) loop positions in loop order.
        rim: (n, 3) unit normal of the mesh face across loop edge ``t -> t+1``.
        forbidden: local pairs ``(i, k)``, ``i < k``, already joined by a mesh edge (a chord
            there would make that edge non-manifold).
    Returns:
        (n-2, 3) long local faces ``(i, k, m)``, ``i < m < k``, each loop edge reversed.
    """
    n = len(pos)
    worst = np.full((n, n), np.inf)
    area = np.zeros((n, n))
    apex = np.zeros((n, n), dtype=np.int64)
    normal = np.zeros((n, n, 3))  # normal of the triangle on top of sub-polygon (i .. k)
    t = np.arange(n - 1)
    worst[t, t + 1] = 0.0
    normal[t, t + 1] = rim[:-1]
    tiny = 1e-12 * np.mean(np.linalg.norm(np.roll(pos, -1, 0) - pos, axis=1)) ** 2
    blocked = np.zeros((n, n), dtype=bool)
    if forbidden:
        blocked[tuple(np.array(sorted(forbidden)).T)] = True
    for d in range(2, n):
        i = np.arange(n - d)[:, None]
        k = i + d
        m = i + np.arange(1, d)[None, :]
        i, k = np.broadcast_to(i, m.shape), np.broadcast_to(k, m.shape)
        cross = np.cross(pos[k] - pos[i], pos[m] - pos[i])  # face (i, k, m)
        dbl = np.linalg.norm(cross, axis=-1)
        unit = _unit(cross)
        w = np.maximum.reduce([worst[i, m], worst[m, k], _angle(unit, normal[i, m]), _angle(unit, normal[m, k])])
        if d == n - 1:  # the closing loop edge n-1 -> 0 has a rim face too
            w = np.maximum(w, _angle(unit, rim[n - 1]))
        w = np.where(dbl <= 2 * tiny, np.maximum(w, _DEGENERATE_ANGLE), w)
        s = area[i, m] + area[m, k] + 0.5 * dbl
        best_w = w.min(1, keepdims=True)
        tie = w <= best_w + 1e-12 * (1 + best_w)
        j = np.where(tie, s, np.inf).argmin(1)
        r = np.arange(len(j))
        ii, kk = i[:, 0], k[:, 0]
        worst[ii, kk] = np.where(blocked[ii, kk], np.inf, w[r, j])
        area[ii, kk], apex[ii, kk], normal[ii, kk] = s[r, j], m[r, j], unit[r, j]
    if not np.isfinite(worst[0, n - 1]):
        raise MeshError("untriangulable_hole", f"a boundary loop of {n} vertices has no triangulation "
                        f"that avoids existing mesh edges")
    out, stack = [], [(0, n - 1)]
    while stack:
        i, k = stack.pop()
        if k - i >= 2:
            m = int(apex[i, k])
            out.append((i, k, m))
            stack += [(i, m), (m, k)]
    return np.array(out, dtype=np.int64)


def _triangulate_ears(pos: np.ndarray, forbidden: set) -> np.ndarray:
    """Ear clipping for long loops: repeatedly cut the ear with the smallest interior angle,
    measured about the loop's mean normal (O(n log n)). Same output convention as
    :func:`_triangulate_dp`; faces ``(c, b, a)`` for an ear ``a -> b -> c`` in loop order."""
    n = len(pos)
    # the patch runs the loop backwards, so its normal is minus the loop's vector area
    up = _unit(-np.cross(pos, np.roll(pos, -1, 0)).sum(0))
    prev, nxt = np.roll(np.arange(n), 1), np.roll(np.arange(n), -1)
    used = set(forbidden)
    version = np.zeros(n, dtype=np.int64)

    def score(b: int) -> float:
        a, c = int(prev[b]), int(nxt[b])
        if (min(a, c), max(a, c)) in used:
            return math.inf
        u, w = pos[a] - pos[b], pos[c] - pos[b]
        theta = math.atan2(float(np.cross(u, w) @ up), float(u @ w))
        return theta if theta >= 0 else theta + 2 * math.pi

    heap = [(score(b), b, 0) for b in range(n)]
    heapq.heapify(heap)
    out, left = [], n
    while left > 3:
        s, b, ver = heapq.heappop(heap)
        if ver != version[b]:
            continue
        if math.isinf(s):
            raise MeshError("untriangulable_hole", f"ear clipping of a boundary loop of {n} vertices "
                            f"found no ear that avoids existing mesh edges")
        a, c = int(prev[b]), int(nxt[b])
        out.append((c, b, a))
        used.add((min(a, c), max(a, c)))
        nxt[a], prev[c], left = c, a, left - 1
        version[b] = -1
        for v in (a, c):
            version[v] += 1
            heapq.heappush(heap, (score(v), v, int(version[v])))
    b = int(np.nonzero(version >= 0)[0][0])
    out.append((int(nxt[b]), b, int(prev[b])))
    return np.array(out, dtype=np.int64)


# ---- 2. refinement -----------------------------------------------------------------------
def _sub(a: list, b: list) -> tuple:
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


def _cross(x: tuple, y: tuple) -> tuple:
    return x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]


def _dot(x: tuple, y: tuple) -> float:
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def _corner_angle(p: list, apex: int, u: int, v: int) -> float:
    """Angle at ``apex`` between ``u`` and ``v`` (plain floats: the flip loop is scalar)."""
    x, y = _sub(p[u], p[apex]), _sub(p[v], p[apex])
    n = _cross(x, y)
    return math.atan2(math.sqrt(_dot(n, n)), _dot(x, y))


def _relax(pos: np.ndarray, tri: np.ndarray, n_rim: int, forbidden: set) -> np.ndarray:
    """Lawson flips towards a Delaunay-like patch.

    An interior edge flips when its two opposite angles sum to more than pi, the flip lowers
    that sum, and the two new faces neither fold against each other nor turn against the quad
    they replace (so no degenerate or inverted face appears). Rim edges (one patch face) never
    flip; new edges avoid existing patch edges and the mesh edges between rim vertices
    (``forbidden``, local indices < ``n_rim``).
    """
    tri, p = tri.copy(), pos.tolist()
    he = {(int(f[c]), int(f[(c + 1) % 3])): fi for fi, f in enumerate(tri) for c in range(3)}
    queue = [(u, v) for (u, v) in he if u < v and (v, u) in he]
    budget = 20 * len(tri) + 100  # 3-D flips have no termination proof: cap them
    while queue and budget > 0:
        u, v = queue.pop()
        if (u, v) not in he or (v, u) not in he:
            continue
        f1, f2 = he[(u, v)], he[(v, u)]
        c = int(tri[f1].sum()) - u - v
        d = int(tri[f2].sum()) - u - v
        old = _corner_angle(p, c, u, v) + _corner_angle(p, d, u, v)
        if old <= math.pi + 1e-12 or (c, d) in he or (d, c) in he \
                or (max(c, d) < n_rim and (min(c, d), max(c, d)) in forbidden):
            continue
        new = _corner_angle(p, u, c, d) + _corner_angle(p, v, c, d)
        n1 = _cross(_sub(p[u], p[c]), _sub(p[d], p[c]))  # face (c, u, d)
        n2 = _cross(_sub(p[v], p[d]), _sub(p[c], p[d]))  # face (d, v, c)
        m1, m2 = _cross(_sub(p[v], p[u]), _sub(p[c], p[u])), _cross(_sub(p[u], p[v]), _sub(p[d], p[v]))
        was = (m1[0] + m2[0], m1[1] + m2[1], m1[2] + m2[2])  # the quad's normal before the flip
        if new >= old or min(_dot(n1, n2), _dot(n1, was), _dot(n2, was)) <= 0:
            continue
        budget -= 1
        tri[f1], tri[f2] = (c, u, d), (d, v, c)
        del he[(u, v)], he[(v, u)]
        he.update({(c, u): f1, (u, d): f1, (d, c): f1, (d, v): f2, (v, c): f2, (c, d): f2})
        queue += [(u, c), (c, v), (v, d), (d, u)]
    return tri


def _refine(pos: np.ndarray, tri: np.ndarray, scale: np.ndarray, forbidden: set,
            density: float) -> tuple[np.ndarray, np.ndarray]:
    """Liepa's refinement: split every triangle whose centroid is farther than
    ``scale / density`` from each corner (at the corner's and the centroid's scale), relax,
    repeat until no triangle splits.

    Args:
        pos: (n, 3) rim positions; tri: (T, 3) local faces; scale: (n,) rim edge scale.
    Returns:
        positions (n + k, 3) (rim first, then the k new vertices) and refined faces.
    """
    n = len(pos)
    for _ in range(MAX_ROUNDS):
        p = pos[tri]
        centre, sc = p.mean(1), scale[tri].mean(1)
        reach = density * np.linalg.norm(p - centre[:, None], axis=2)
        split = ((reach > sc[:, None]) & (reach > scale[tri])).all(1)
        if not split.any():
            break
        x = len(pos) + np.arange(int(split.sum()))
        a, b, c = tri[split].T
        pos, scale = np.vstack([pos, centre[split]]), np.concatenate([scale, sc[split]])
        tri = np.vstack([tri[~split], np.stack([a, b, x], 1), np.stack([b, c, x], 1), np.stack([c, a, x], 1)])
        tri = _relax(pos, tri, n, forbidden)
    return pos, tri


def _fill_loop(verts: np.ndarray, faces: np.ndarray, edges: np.ndarray, scale: np.ndarray,
               loop: np.ndarray, density: float, dp_max_loop: int) -> tuple[np.ndarray, np.ndarray]:
    """Patch of one loop: new vertex positions (k, 3) and faces (T, 3) in local indices (loop
    position ``t < n`` for ``loop[t]``, ``n + j`` for new vertex ``j``)."""
    n, nv = len(loop), len(verts)
    pos = verts[loop]
    rim_faces = _halfedge_faces(faces, nv, loop, np.roll(loop, -1))
    p = verts[faces[rim_faces]]
    rim = _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
    local = np.full(nv, -1)
    local[loop] = np.arange(n)
    pair = local[edges]
    pair = np.sort(pair[(pair >= 0).all(1)], 1)
    chord = (pair[:, 1] - pair[:, 0] > 1) & ~((pair[:, 0] == 0) & (pair[:, 1] == n - 1))
    forbidden = {(int(i), int(k)) for i, k in pair[chord]}
    tri = _triangulate_dp(pos, rim, forbidden) if n <= dp_max_loop else _triangulate_ears(pos, forbidden)
    pos, tri = _refine(pos, tri, scale[loop], forbidden, density)
    return pos[n:], tri


# ---- 3. fairing --------------------------------------------------------------------------
def _operator(mesh: Meshes, fairing: str, weights: str) -> scipy.sparse.csr_matrix:
    if weights == "uniform":
        lap = to_scipy(laplacian(mesh, "uniform", "row"))  # umbrella I - D^-1 W
        return (lap @ lap).tocsr() if fairing == "bilaplacian" else lap
    c = to_scipy(cotmatrix(mesh))
    if fairing == "harmonic":
        return c
    area = vertex_areas(mesh).detach().cpu().numpy()
    inv = scipy.sparse.diags(np.where(area > 0, 1 / np.where(area > 0, area, 1), 0.0))
    return (c @ inv @ c).tocsr()  # C M^-1 C


def fair(verts: np.ndarray, faces: np.ndarray, free: np.ndarray, fairing: str, weights: str) -> np.ndarray:
    """(V, 3) positions with the ``free`` vertices solving ``K x = 0`` for the fairing operator
    K and every other vertex fixed. Cotangent weights are taken at the uniform solution (the
    refined patch's initial positions lie on a piecewise-flat surface).

    Only ``faces`` (F, 3) enter, so a caller may pass just the faces around the free vertices:
    K's free rows are exact as long as every face at a free vertex or at one of its neighbours
    is there.
    """
    used = np.zeros(len(verts), dtype=bool)
    used[faces.ravel()] = True
    index = np.cumsum(used) - 1
    x = verts[used].copy()
    local = Meshes(x, index[faces], validate=False)
    sub_free = free[used]
    u, fixed = np.nonzero(sub_free)[0], np.nonzero(~sub_free)[0]
    for w in ["uniform"] if weights == "uniform" else ["uniform", "cotan"]:
        k = _operator(local.with_verts(torch.as_tensor(x)), fairing, w)
        rhs = -(k[u][:, fixed] @ x[fixed])
        x[u] = scipy.sparse.linalg.spsolve(k[u][:, u].tocsc(), rhs).reshape(-1, 3)
    out = verts.copy()
    out[used] = x
    return out


def _place(verts: np.ndarray, near: np.ndarray, faces: np.ndarray, vert_loop: np.ndarray,
           face_loop: np.ndarray, fairing: str, weights: str) -> np.ndarray:
    """Fair all patches at once on the faces ``near`` them; a loop whose bi-Laplacian fill turns
    a patch face by more than 90 degrees against its initial (flat) triangle, as when closing
    a flat sheet's border, is re-faired harmonically (a maximum principle: no overshoot)."""
    out = fair(verts, near, vert_loop >= 0, fairing, weights)
    if fairing == "bilaplacian":
        patch = face_loop >= 0
        before, after = (np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
                         for x in (verts[faces[patch]], out[faces[patch]]))
        turned = np.unique(face_loop[patch][(before * after).sum(1) <= 0])
        if turned.size:
            out = fair(out, near, np.isin(vert_loop, turned), "harmonic", weights)
    return out


# ---- public API --------------------------------------------------------------------------
def close_holes(mesh: Meshes, loops: Sequence[int] | None = None, *, keep_longest_open: bool = False,
                fairing: str = "bilaplacian", weights: str = "cotan", density: float = DENSITY,
                dp_max_loop: int = DP_MAX_LOOP) -> HoleFilling:
    """Close boundary loops of one mesh with refined, faired patches (spec §3 step 1).

    Args:
        mesh: a batch of one manifold, consistently oriented mesh.
        loops: indices into ``mesh.topology.boundary_loops`` to fill (default: every loop).
        keep_longest_open: with ``loops=None``, leave the longest loop (by length) open, e.g.
            the outer border of an open scan.
        fairing: ``"bilaplacian"`` (smooth join, uses two rings of the surrounding mesh) or
            ``"harmonic"`` (membrane). A loop whose bi-Laplacian fill folds (a patch face
            turned by more than 90 degrees from its initial triangle, e.g. closing a flat
            sheet's border) is re-faired harmonically.
        weights: ``"uniform"`` umbrella operator ``L = I - D^-1 W`` (``K = L^2``) or
            ``"cotan"`` (``K = C M^-1 C``, resp. ``C``, evaluated at the uniform solution).
        density: Liepa's factor alpha; larger gives a denser patch.
        dp_max_loop: loops with more vertices use ear clipping instead of the dynamic programme.

    Returns:
        :class:`HoleFilling`.

    Raises:
        InputError: a batch, bad ``loops`` (nonexistent, repeated), unknown options.
        MeshError: non-manifold or inconsistently oriented input, or a loop that cannot be
            triangulated without duplicating an existing edge.
    """
    check_single_manifold(mesh, "close_holes")
    if fairing not in FAIRINGS or weights not in WEIGHTS:
        raise InputError(f"fairing must be one of {FAIRINGS} and weights one of {WEIGHTS}, "
                         f"got {fairing!r}, {weights!r}")
    if not density > 0 or dp_max_loop < 0:
        raise InputError(f"density must be positive and dp_max_loop >= 0, got {density}, {dp_max_loop}")
    topo = mesh.topology
    verts = mesh.verts_packed().detach().cpu().double().numpy()
    faces, edges = mesh.faces_packed().cpu().numpy(), topo.edges.cpu().numpy()
    chosen = _select_loops(topo, verts, loops, keep_longest_open)
    scale = _vertex_scale(verts, edges)
    # per vertex / face: the index of the loop whose patch it belongs to, -1 for the input
    new_verts, new_faces = [verts], [faces]
    vert_loop, face_loop = [np.full(len(verts), -1)], [np.full(len(faces), -1)]
    n_total = len(verts)
    for j, loop in enumerate(chosen):
        lp = loop.cpu().numpy()
        pts, tri = _fill_loop(verts, faces, edges, scale, lp, density, dp_max_loop)
        new_faces.append(np.concatenate([lp, n_total + np.arange(len(pts))])[tri])
        new_verts.append(pts)
        vert_loop.append(np.full(len(pts), j))
        face_loop.append(np.full(len(tri), j))
        n_total += len(pts)
    all_v, all_f = np.vstack(new_verts), np.vstack(new_faces)
    vert_loop, face_loop = np.concatenate(vert_loop), np.concatenate(face_loop)
    patch_v = vert_loop >= 0
    if patch_v.any():
        near = patch_v.copy()
        near[np.concatenate([lp.cpu().numpy() for lp in chosen])] = True
        all_v = _place(all_v, all_f[near[all_f].any(1)], all_f, vert_loop, face_loop, fairing, weights)
    out = Meshes(torch.as_tensor(all_v, dtype=mesh.dtype), torch.as_tensor(all_f), device=mesh.device,
                 allow=mesh.allow)
    dev = mesh.device
    patch_vertices = torch.as_tensor(patch_v, device=dev)
    damaged = patch_vertices.clone()
    for loop in chosen:
        damaged[loop.to(dev)] = True
    return HoleFilling(out, patch_vertices, torch.arange(len(all_f), device=dev) >= len(faces),
                       [lp.to(dev) for lp in chosen], damaged)


def damaged_edges(meshes: Meshes, vertex_mask: torch.Tensor) -> torch.Tensor:
    """(E,) bool over ``meshes.topology.edges``: edges with at least one endpoint in
    ``vertex_mask`` (V,) bool, the edges where ``M_E`` is forced to 0 (spec §3 step 3)."""
    check_meshes(meshes, "damaged_edges")
    n = meshes.verts_packed().shape[0]
    if not isinstance(vertex_mask, torch.Tensor) or vertex_mask.dtype != torch.bool or vertex_mask.shape != (n,):
        raise InputError(f"damaged_edges: vertex_mask must be a ({n},) bool tensor, got "
                         f"{getattr(vertex_mask, 'dtype', type(vertex_mask).__name__)} "
                         f"{tuple(getattr(vertex_mask, 'shape', ()))}")
    return vertex_mask.to(meshes.device)[meshes.topology.edges].any(1)


def cut_hole(mesh: Meshes, center: int, radius: float, *, geodesic: bool = False) -> CutHole:
    """Remove the faces with a vertex inside a ball around vertex ``center`` (a test hole).

    The ball is Euclidean, or geodesic along mesh edges (Dijkstra) with ``geodesic=True``. The
    cut is then made manifold: faces at non-manifold vertices (two parts of the hole touching)
    and "teeth" (faces with two or more edges on the cut) are removed too, until neither is
    left; of every input component only its largest remaining piece is kept, so the cut never
    leaves islands or severed tips.

    Raises:
        InputError: a batch, ``center`` out of range, ``radius <= 0``, or a cut that removes
            every face.
        MeshError: non-manifold or inconsistently oriented input.
    """
    check_single_manifold(mesh, "cut_hole")
    n = mesh.verts_packed().shape[0]
    if not 0 <= int(center) < n or not radius > 0:
        raise InputError(f"cut_hole needs 0 <= center < {n} and radius > 0, got {center}, {radius}")
    topo = mesh.topology
    verts = mesh.verts_packed().detach().cpu()
    faces = mesh.faces_packed().cpu()
    inside = torch.as_tensor(_ball(verts.numpy(), topo.edges.cpu().numpy(), int(center), radius, geodesic))
    removed = inside[faces].any(1)
    removed = _make_manifold_cut(faces, removed, topo, n)
    if bool(removed.all()):
        raise InputError(f"cut_hole: a radius of {radius} removes the whole mesh")
    kept_f = faces[~removed]
    used = torch.zeros(n, dtype=torch.bool)
    used[kept_f.reshape(-1)] = True
    new_index = torch.cumsum(used.long(), 0) - 1
    out = Meshes(verts[used].to(mesh.dtype), new_index[kept_f], device=mesh.device, allow=mesh.allow)
    rim = torch.zeros(n, dtype=torch.bool)
    rim[faces[removed].reshape(-1)] = True
    rim = rim[used].to(mesh.device)
    cut_loops = [i for i, lp in enumerate(out.topology.boundary_loops) if bool(rim[lp].any())]
    r_used = torch.zeros(n, dtype=torch.bool)
    r_used[faces[removed].reshape(-1)] = True
    r_index = torch.cumsum(r_used.long(), 0) - 1
    dev = mesh.device
    return CutHole(out, torch.nonzero(used).reshape(-1).to(dev), removed.to(dev),
                   verts[r_used].to(device=dev, dtype=mesh.dtype), r_index[faces[removed]].to(dev),
                   torch.nonzero(r_used).reshape(-1).to(dev), cut_loops)


def _ball(verts: np.ndarray, edges: np.ndarray, center: int, radius: float, geodesic: bool) -> np.ndarray:
    """(V,) bool: vertices closer than ``radius`` to vertex ``center``."""
    if not geodesic:
        return np.linalg.norm(verts - verts[center], axis=1) < radius
    from scipy.sparse.csgraph import dijkstra

    length = np.linalg.norm(verts[edges[:, 0]] - verts[edges[:, 1]], axis=1)
    g = scipy.sparse.coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(len(verts),) * 2)
    return dijkstra(g, directed=False, indices=center, limit=radius) < radius


def _make_manifold_cut(faces: torch.Tensor, removed: torch.Tensor, topo: Topology, n: int) -> torch.Tensor:
    """Grow the removed-face mask (F,) until the kept faces form a manifold whose cut has no
    teeth, then keep only the largest remaining piece of every input component.

    Each round looks only at the kept faces around the rim (the vertices of removed faces):
    they hold the whole fan of every rim vertex and both faces of every edge between two rim
    vertices, so the fan and cut-edge tests there are exact.
    """
    interior_in = topo.edge_face_count[topo.face_edges] == 2  # (F, 3): edge interior in the input
    removed = removed.clone()
    while True:
        rim = torch.zeros(n, dtype=torch.bool)
        rim[faces[removed].reshape(-1)] = True
        ids = torch.nonzero(~removed & rim[faces].any(1)).reshape(-1)
        if ids.numel() == 0:
            break
        t = Topology(faces[ids], n)
        on_cut = (t.is_boundary_edge & rim[t.edges].all(1))[t.face_edges] & interior_in[ids]
        bad = on_cut.sum(1) >= 2
        nm = t.non_manifold_vertices
        nm = nm[rim[nm]]
        if nm.numel():
            bad |= torch.isin(faces[ids], nm).any(1)
        if not bool(bad.any()):
            break
        removed[ids[bad]] = True
    kept = torch.nonzero(~removed).reshape(-1)
    if kept.numel():
        piece = torch.as_tensor(_face_components(faces[kept].numpy(), n))
        origin = torch.as_tensor(_face_components(faces.numpy(), n))[kept]
        sizes = torch.bincount(piece)
        best = torch.zeros(int(origin.max()) + 1, dtype=torch.long)
        best.scatter_reduce_(0, origin, sizes[piece], reduce="amax")
        removed[kept[sizes[piece] < best[origin]]] = True
    return removed


def _face_components(faces: np.ndarray, n: int) -> np.ndarray:
    """(F,) connected-component label of each face (faces sharing a vertex are connected)."""
    from scipy.sparse.csgraph import connected_components

    e = faces[:, [0, 1, 1, 2]].reshape(-1, 2)
    g = scipy.sparse.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1][faces[:, 0]]
