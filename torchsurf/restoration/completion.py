"""Context-aware completion pre-processing (thesis ch. 2 §2.3, spec §3; pitfalls 13, 14).

:func:`merge_patch` replaces a region of interest of a mesh (or fills one of its holes) with
an aligned template patch: the region's faces are removed, the template's boundary loop
``b_P`` is identified with the hole loop ``b_0`` (equal vertex counts, after splitting the
longest boundary edges of the shorter loop), the ``b_P`` vertices take the ``b_0`` positions,
and the two parts become one consistently oriented manifold mesh. The band ``strip(b_0)``
around the seam plays the role of ``S_D`` in the ADMM: ``M_V = ~strip_vertices`` (so the
template keeps fidelity to its initial positions away from the seam) and ``M_E`` on
``strip_edges`` is the user's choice (0 smooth, 1 sharp, or the sharp-edge test).

:func:`fandisk_corner_example` builds the synthetic example of thesis Fig. 2.11: a hole
around a sharp corner and a slightly larger, shifted and scaled copy of the removed surface as
the template.

Conventions as in :mod:`torchsurf.restoration.holes`: one mesh per call, float64 geometry on
the CPU, results on the input's device; loops run with their mesh on the left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..errors import InputError
from ..ops.curvature import angle_defect
from ..ops.geometry import dihedral_angles, edge_lengths
from ..structures.meshes import Meshes
from .holes import CutHole, check_single_manifold, cut_hole, damaged_edges

#: Sharp-edge threshold of the corner search (spec §1.4: th = 30 degrees).
SHARP_DEGREES = 30.0


@dataclass(frozen=True)
class Completion:
    """Result of :func:`merge_patch`; every mask is over the merged mesh.

    Attributes:
        meshes: the merged mesh (batch of one): the kept mesh vertices first (in input order,
            then the midpoints of any split hole edges), then the template's interior vertices;
            the kept mesh faces first, then the template faces.
        template_vertices: (V,) bool, vertices that come from the template's interior (the
            ``b_P`` vertices are identified with ``b_0`` and count as mesh vertices).
        template_faces: (F,) bool, faces from the template.
        seam: (n,) long, ``b_0`` in merged indices, in the mesh's loop orientation.
        seam_patch_vertices: (n,) long, the template vertex identified with ``seam[j]``, as an
            index into the template's vertices (split midpoints appended after them).
        patch_reversed: whether the template's orientation was flipped to match the mesh.
        strip_vertices: (V,) bool, ``strip(b_0)``: vertices of the triangles within
            ``strip_rings`` face rings of ``b_0``, on both sides. ``M_V = ~strip_vertices``.
        strip_faces: (F,) bool, those triangles.
        strip_edges: (E,) bool over ``meshes.topology.edges``: edges with an endpoint in the
            strip (the rule of :func:`~torchsurf.restoration.holes.damaged_edges`), where the
            user picks ``M_E``.
        fidelity_target: (V, 3) the initial merged positions ``V^(0)``, the ADMM's ``V_0``.
        mesh_vertex_index: (V,) long, input-mesh index of each merged vertex, -1 for template
            vertices and split midpoints.
        patch_vertex_index: (V,) long, template index of each template vertex, -1 elsewhere.
    """

    meshes: Meshes
    template_vertices: torch.Tensor
    template_faces: torch.Tensor
    seam: torch.Tensor
    seam_patch_vertices: torch.Tensor
    patch_reversed: bool
    strip_vertices: torch.Tensor
    strip_faces: torch.Tensor
    strip_edges: torch.Tensor
    fidelity_target: torch.Tensor
    mesh_vertex_index: torch.Tensor
    patch_vertex_index: torch.Tensor


@dataclass(frozen=True)
class CornerExample:
    """Output of :func:`fandisk_corner_example`.

    Attributes:
        corner: input index of the corner vertex the hole is centred on.
        cut: the hole (:class:`~torchsurf.restoration.holes.CutHole`; ``cut.meshes`` is ``M_0``).
        patch: the template ``P``: the removed surface grown by one face ring, scaled about the
            corner and shifted.
        completion: ``merge_patch(cut.meshes, None, patch, loop=cut.loops[0])``.
    """

    corner: int
    cut: CutHole
    patch: Meshes
    completion: Completion


# ---- boundary-edge splitting -------------------------------------------------------------
def split_boundary_edges(verts: np.ndarray, faces: np.ndarray, loop: np.ndarray, count: int
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the longest edge of a boundary loop at its midpoint, ``count`` times.

    The edge's triangle ``(u, v, w)`` becomes ``(u, m, w)`` (in place) and ``(m, v, w)``
    (appended), so the mesh stays manifold and consistently oriented.

    Args:
        verts: (V, 3); faces: (F, 3); loop: (n,) boundary loop in face orientation.
    Returns:
        verts (V + count, 3) with the midpoints appended, faces (F + count, 3), loop
        (n + count,) with each midpoint between its edge's ends.
    """
    verts = np.vstack([verts, np.zeros((count, 3))])
    faces, loop = [list(f) for f in faces], [int(i) for i in loop]
    n_v = len(verts) - count
    key = {}
    for fi, f in enumerate(faces):
        for c in range(3):
            key[(f[c], f[(c + 1) % 3])] = fi
    for _ in range(count):
        p = verts[loop]
        t = int(np.linalg.norm(np.roll(p, -1, 0) - p, axis=1).argmax())
        u, v = loop[t], loop[(t + 1) % len(loop)]
        fi = key.pop((u, v))
        w = sum(faces[fi]) - u - v
        m = n_v
        n_v += 1
        verts[m] = 0.5 * (verts[u] + verts[v])
        faces[fi] = [u, m, w]
        faces.append([m, v, w])
        key[(u, m)], key[(m, v)] = fi, len(faces) - 1
        loop.insert(t + 1, m)
    return verts, np.array(faces, dtype=np.int64).reshape(-1, 3), np.array(loop, dtype=np.int64)


def best_correspondence(patch_loop_pos: np.ndarray, hole_loop_pos: np.ndarray) -> tuple[int, int]:
    """Cyclic shift ``s`` and direction ``r`` (+1 or -1) minimising
    ``sum_j |P_j - X_{(s + r j) mod n}|`` for the loops ``P`` (patch) and ``X`` (hole), both
    (n, 3). A correctly oriented patch fills the hole with ``r = -1`` (its boundary runs
    against ``b_0``)."""
    n = len(hole_loop_pos)
    dist = np.linalg.norm(patch_loop_pos[:, None, :] - hole_loop_pos[None, :, :], axis=2)  # (j, i)
    j = np.arange(n)
    best = None
    for r in (-1, 1):
        cost = dist[j[None, :], (j[:, None] + r * j[None, :]) % n].sum(1)  # (shift,)
        s = int(cost.argmin())
        if best is None or cost[s] < best[0]:
            best = (cost[s], s, r)
    return best[1], best[2]


# ---- merge -------------------------------------------------------------------------------
def _hole(mesh: Meshes, region_faces, loop: int | None):
    """Vertices, faces, b_0 and input index of each vertex of the mesh with the region removed."""
    verts = mesh.verts_packed().detach().cpu().double().numpy()
    faces = mesh.faces_packed().cpu().numpy()
    if region_faces is None:
        loops = mesh.topology.boundary_loops
        if loop is None and len(loops) != 1:
            raise InputError(f"merge_patch: the mesh has {len(loops)} boundary loops; pass loop= to pick the hole")
        loop = 0 if loop is None else int(loop)
        if not 0 <= loop < len(loops):
            raise InputError(f"merge_patch: loop {loop} does not exist ({len(loops)} boundary loops)")
        return verts, faces, loops[loop].cpu().numpy(), np.arange(len(verts))
    region = torch.as_tensor(region_faces).cpu()
    if region.dtype != torch.bool or region.shape != (len(faces),):
        raise InputError(f"merge_patch: region_faces must be a ({len(faces)},) bool mask, got "
                         f"{region.dtype} {tuple(region.shape)}")
    region = region.numpy()
    if not region.any() or region.all():
        raise InputError("merge_patch: region_faces must select some but not all faces")
    kept = faces[~region]
    used = np.zeros(len(verts), dtype=bool)
    used[kept.ravel()] = True
    index = np.cumsum(used) - 1
    rest = Meshes(verts[used], index[kept], validate=False)
    bad = [p.message for p in rest.reports[0].errors if p.name != "degenerate_faces"]
    if bad:
        raise InputError(f"merge_patch: removing region_faces leaves an invalid mesh: {bad[0]}")
    rim = np.zeros(len(verts), dtype=bool)
    rim[faces[region].ravel()] = True
    opened = [lp.numpy() for lp in rest.topology.boundary_loops if rim[used][lp.numpy()].any()]
    if len(opened) != 1:
        raise InputError(f"merge_patch: region_faces must be a disk; removing it opens {len(opened)} loops")
    return verts[used], index[kept], opened[0], np.nonzero(used)[0]


def _rings(faces: np.ndarray, seed: np.ndarray, rings: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V,) and faces (F,) of the triangles within ``rings`` face rings of ``seed``."""
    verts, touch = seed.copy(), np.zeros(len(faces), dtype=bool)
    for _ in range(rings):
        touch = verts[faces].any(1)
        verts = np.zeros_like(verts)
        verts[faces[touch].ravel()] = True
    return verts | seed, touch


def merge_patch(mesh: Meshes, region_faces: torch.Tensor | None, patch: Meshes, *, loop: int | None = None,
                strip_rings: int = 2) -> Completion:
    """Replace a region of ``mesh`` (or fill a hole) with the aligned template ``patch``.

    Args:
        mesh: a batch of one manifold, consistently oriented mesh ``M_0``.
        region_faces: (F,) bool faces ``T̄`` to replace (they must form a disk), or ``None``
            when the region is already a hole.
        patch: a batch of one manifold, oriented disk (one boundary loop ``b_P``), aligned
            with the region (spec §3 assumes the rigid registration is done).
        loop: with ``region_faces=None``, index into ``mesh.topology.boundary_loops`` of the
            hole (default: the only loop).
        strip_rings: width of ``strip(b_0)`` in face rings on each side (>= 2 per the thesis).

    The shorter of ``b_0`` and ``b_P`` gets its longest boundary edges split until both have
    the same count. The correspondence is the cyclic shift and direction with the least
    summed distance (:func:`best_correspondence`); if it runs along ``b_0`` rather than
    against it, the template faces are reversed (``patch_reversed``).

    Raises:
        InputError: batches, a bad mask, a region that is not a disk, a patch without exactly
            one boundary loop, ``strip_rings < 1``.
        MeshError: non-manifold or inconsistently oriented inputs, or a merge that is not a
            valid mesh (e.g. the template joins two seam vertices the mesh already joins).
    """
    check_single_manifold(mesh, "merge_patch")
    check_single_manifold(patch, "merge_patch (patch)")
    if strip_rings < 1:
        raise InputError(f"strip_rings must be >= 1, got {strip_rings}")
    xv, xf, b0, mesh_index = _hole(mesh, region_faces, loop)
    p_loops = patch.topology.boundary_loops
    if len(p_loops) != 1:
        raise InputError(f"merge_patch: the patch must have one boundary loop, it has {len(p_loops)}")
    pv = patch.verts_packed().detach().cpu().double().numpy()
    pf = patch.faces_packed().cpu().numpy()
    bp = p_loops[0].cpu().numpy()
    n_mesh_in = len(xv)
    if len(b0) < len(bp):
        xv, xf, b0 = split_boundary_edges(xv, xf, b0, len(bp) - len(b0))
    elif len(bp) < len(b0):
        pv, pf, bp = split_boundary_edges(pv, pf, bp, len(b0) - len(bp))
    shift, direction = best_correspondence(pv[bp], xv[b0])
    n = len(b0)
    position = (shift + direction * np.arange(n)) % n  # seam position of each b_P vertex
    seam_patch = np.empty(n, dtype=np.int64)
    seam_patch[position] = bp
    reversed_ = direction == 1
    if reversed_:
        pf = pf[:, [0, 2, 1]]
    interior = np.ones(len(pv), dtype=bool)
    interior[bp] = False
    to_merged = np.full(len(pv), -1)
    to_merged[bp] = b0[position]
    to_merged[interior] = len(xv) + np.arange(int(interior.sum()))
    verts = np.vstack([xv, pv[interior]])
    faces = np.vstack([xf, to_merged[pf]])
    dev = mesh.device
    out = Meshes(torch.as_tensor(verts, dtype=mesh.dtype), torch.as_tensor(faces), device=dev, allow=mesh.allow)
    seam_mask = np.zeros(len(verts), dtype=bool)
    seam_mask[b0] = True
    strip_v, strip_f = _rings(faces, seam_mask, strip_rings)
    from_patch = np.arange(len(verts)) >= len(xv)
    mesh_vi = np.full(len(verts), -1)
    mesh_vi[:n_mesh_in] = mesh_index
    patch_vi = np.full(len(verts), -1)
    patch_vi[from_patch] = np.nonzero(interior)[0]

    def t(x):
        return torch.as_tensor(x, device=dev)

    strip_vertices = t(strip_v)
    return Completion(out, t(from_patch), t(np.arange(len(faces)) >= len(xf)), t(b0), t(seam_patch), reversed_,
                      strip_vertices, t(strip_f), damaged_edges(out, strip_vertices),
                      out.verts_packed().detach().clone(), t(mesh_vi), t(patch_vi))


# ---- the Fig. 2.11 example ---------------------------------------------------------------
def find_corner(mesh: Meshes, sharp_degrees: float = SHARP_DEGREES) -> int:
    """Index of the vertex with the largest angle defect among those on at least three sharp
    edges (dihedral angle above ``sharp_degrees``): the tip of a convex sharp corner.

    Raises:
        InputError: no vertex has three sharp edges.
    """
    check_single_manifold(mesh, "find_corner")
    topo = mesh.topology
    sharp = dihedral_angles(mesh.verts_packed().detach(), topo) > math.radians(sharp_degrees)
    count = torch.bincount(topo.edges[sharp].reshape(-1), minlength=topo.n_verts)
    candidates = torch.nonzero(count >= 3).reshape(-1)
    if candidates.numel() == 0:
        raise InputError(f"find_corner: no vertex has three edges sharper than {sharp_degrees} degrees")
    defect = angle_defect(mesh.detach())[candidates]
    return int(candidates[defect.argmax()])


def fandisk_corner_example(mesh: Meshes, corner: int | None = None, *, radius: float = 4.0,
                           shift: float = 0.3, scale: float = 1.03, direction=(1.0, 1.0, 1.0),
                           strip_rings: int = 2) -> CornerExample:
    """The completion set-up of thesis Fig. 2.11 on any mesh with a sharp corner (fandisk).

    A hole of ``radius`` mean edge lengths is cut around ``corner`` (default:
    :func:`find_corner`); the template is the removed surface grown by one face ring, scaled
    by ``scale`` about the corner and translated by ``shift`` mean edge lengths along
    ``direction``, so ``b_P`` is larger than ``b_0`` and slightly shifted, as in the thesis.
    :func:`merge_patch` then splits hole edges until the counts agree and merges.
    """
    check_single_manifold(mesh, "fandisk_corner_example")
    corner = find_corner(mesh) if corner is None else int(corner)
    topo = mesh.topology
    v = mesh.verts_packed().detach()
    ebar = float(edge_lengths(v, topo.edges).mean())
    cut = cut_hole(mesh, corner, radius * ebar)
    if len(cut.loops) != 1:
        raise InputError(f"fandisk_corner_example: the cut opened {len(cut.loops)} loops; change radius")
    faces = mesh.faces_packed()
    near = torch.zeros(v.shape[0], dtype=torch.bool, device=v.device)
    near[faces[cut.removed_face_mask].reshape(-1)] = True
    grown = faces[near[faces].any(1)]
    used = torch.zeros_like(near)
    used[grown.reshape(-1)] = True
    index = torch.cumsum(used.long(), 0) - 1
    d = torch.as_tensor(direction, dtype=v.dtype, device=v.device)
    d = d / d.norm()
    centre = v[corner]
    pv = centre + scale * (v[used] - centre) + shift * ebar * d
    patch = Meshes(pv, index[grown], allow=mesh.allow)
    return CornerExample(corner, cut, patch, merge_patch(cut.meshes, None, patch, loop=cut.loops[0],
                                                         strip_rings=strip_rings))

