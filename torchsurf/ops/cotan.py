"""The per-face cotangent pass shared by the cotangent Laplacian and the mass matrices.

This is the hot path of operator assembly. Faces are processed in chunks so the dozen
temporaries per face stay in cache (measured 1.6x faster than whole-array ops on a 650k-face
mesh), and the per-corner results are scattered straight into per-edge and per-vertex sums.
"""

from __future__ import annotations

import torch

from ..structures.meshes import Meshes
from .assembly import face_chunks

KINDS = ("voronoi", "barycentric", "circumcentric")


def cotangent_kernel(verts_t: torch.Tensor, faces_t: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-corner half-cotangents from edge lengths, in corner-major layout for speed.

    Uses ``cot(theta_c) = (l_a + l_b - l_c) / (4 A)`` with ``l`` the squared lengths of the
    edges opposite each corner: one cross product per face and only contiguous 1-D ops (this
    is the hot path of operator assembly). Zero-area faces get zero cotangents, so their
    stiffness contribution is dropped instead of turning operators into inf/NaN (libigl
    returns inf/NaN there).

    Args:
        verts_t: (3, V) contiguous transposed vertices; faces_t: (3, F) long transposed faces.
    Returns:
        half_cot: (3, F) ``cot(theta_c) / 2``; sq_len: (3, F) squared length of the edge
        opposite corner c; double_area: (F,) ``2 A``.
    """
    idx = faces_t.reshape(-1)
    # (corner, F) per coordinate, one 1-D gather each: several times faster on the CPU than one
    # gather along dim 1 of (3, V)
    x, y, z = (verts_t[k].index_select(0, idx).view(3, -1) for k in range(3))
    # the edges opposite corners 0, 1, 2, per coordinate
    ex, ey, ez = ((p[2] - p[1], p[0] - p[2], p[1] - p[0]) for p in (x, y, z))
    sq = torch.stack([ex[c] * ex[c] + ey[c] * ey[c] + ez[c] * ez[c] for c in range(3)])
    cx = ey[1] * ez[2] - ez[1] * ey[2]
    cy = ez[1] * ex[2] - ex[1] * ez[2]
    cz = ex[1] * ey[2] - ey[1] * ex[2]
    dbl2 = cx * cx + cy * cy + cz * cz
    # clamp before sqrt/division and select after, so zero-area faces give zero (not NaN) gradients
    nonzero = dbl2 > 0
    root = torch.sqrt(dbl2.clamp(min=torch.finfo(dbl2.dtype).tiny))
    dbl = root * nonzero  # = where(nonzero, root, 0) for finite root, at a third of its cost
    inv = (0.25 / root) * nonzero
    half_cot = torch.sub(sq.sum(0), sq, alpha=2) * inv
    return half_cot, sq, dbl


def corner_areas(half_cot: torch.Tensor, sq: torch.Tensor, dbl: torch.Tensor, kind: str) -> torch.Tensor:
    """(3, F) share of each face's area at each corner (see :func:`~torchsurf.ops.mass.vertex_areas`), from the
    outputs of :func:`cotangent_kernel`."""
    area = dbl / 2
    if kind == "barycentric":
        return (area / 3).expand(3, -1)
    # corner c gets (l_{c+1} cot_{c+1} + l_{c+2} cot_{c+2}) / 8: the sum over the other corners
    prod = sq * half_cot
    per_corner = (prod.sum(0) - prod) / 4
    if kind == "circumcentric":
        return per_corner
    obtuse = half_cot < 0
    fallback = area * torch.where(obtuse, 0.5, 0.25)  # A/2 at the obtuse corner, A/4 at the others
    return torch.where(obtuse.any(0), fallback, per_corner)


def cotan_pass(meshes: Meshes, edge_weights: bool = True, mass: str | None = None
               ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """One pass over the faces: cotangent edge weights and/or vertex areas.

    Where no gradient is recorded, a pass for the weights or the Voronoi areas computes both
    (a third more than one alone) and keeps them on ``meshes`` until its vertices change, so
    ``cotmatrix`` and ``massmatrix`` of one batch share one pass (each call gets its own copy).

    Returns:
        weights: (E,) ``(cot alpha + cot beta) / 2`` per edge, or None;
        areas: (V,) vertex areas of kind ``mass`` (see :func:`corner_areas`), or None.
    """
    verts = meshes.verts_packed()
    if mass not in (None, "voronoi") or (verts.requires_grad and torch.is_grad_enabled()):
        return _face_pass(meshes, edge_weights, mass)
    memo = getattr(meshes, "_cotan_memo", None)
    if memo is None or memo[0] != verts._version:
        memo = (verts._version, *_face_pass(meshes, True, "voronoi"))
        meshes._cotan_memo = memo
    return memo[1].clone() if edge_weights else None, memo[2].clone() if mass else None


def _face_pass(meshes: Meshes, edge_weights: bool, mass: str | None
               ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    topo = meshes.topology
    vt = meshes.verts_packed().T.contiguous()
    w = vt.new_zeros(topo.n_edges) if edge_weights else None
    a = vt.new_zeros(topo.n_verts) if mass else None
    for faces_t, face_edges_t in face_chunks(topo):
        half_cot, sq, dbl = cotangent_kernel(vt, faces_t)
        if w is not None:
            w.index_add_(0, face_edges_t.reshape(-1), half_cot.reshape(-1))
        if a is not None:
            a.index_add_(0, faces_t.reshape(-1), corner_areas(half_cot, sq, dbl, mass).reshape(-1))
    return w, a
