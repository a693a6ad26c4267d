"""Vertex areas and mass matrices (the ``A_i`` of thesis (1.23))."""

from __future__ import annotations

import torch

from ..errors import InputError
from ..structures.meshes import Meshes
from ..structures.topology import NEXT, PREV
from .assembly import diagonal
from .geometry import corner_cotangents, face_areas, face_corners

KINDS = ("voronoi", "barycentric", "circumcentric")


def vertex_areas(meshes: Meshes, kind: str = "voronoi") -> torch.Tensor:
    """(V,) area of each vertex's cell; the cells of a mesh sum to its total area.

    Args:
        kind: ``"voronoi"`` — Meyer et al. mixed area (libigl ``MASSMATRIX_TYPE_VORONOI``): the
            circumcentric Voronoi share on non-obtuse faces, ``A/2`` to the obtuse corner and
            ``A/4`` to the others on obtuse faces (always positive); ``"barycentric"`` — a
            third of each incident face; ``"circumcentric"`` — the pure Voronoi formula on
            every face (can be negative; for tests).
    """
    if kind not in KINDS:
        raise InputError(f"mass kind must be one of {KINDS}, got {kind!r}")
    v, f = meshes.verts_packed(), meshes.faces_packed()
    area = face_areas(v, f)
    if kind == "barycentric":
        per_corner = (area / 3)[:, None].expand(-1, 3)
    else:
        a, b = face_corners(v, f)
        dot = (a * b).sum(-1)
        cot = corner_cotangents(v, f)
        la2, lb2 = (a * a).sum(-1), (b * b).sum(-1)
        # corner c: edge a = (c, c+1) is opposite corner c+2, edge b = (c, c+2) opposite c+1
        per_corner = (la2 * cot[:, PREV.to(f.device)] + lb2 * cot[:, NEXT.to(f.device)]) / 8
        if kind == "voronoi":
            obtuse = dot < 0
            face_obtuse = obtuse.any(1, keepdim=True)
            fallback = torch.where(obtuse, area[:, None] / 2, area[:, None] / 4)
            per_corner = torch.where(face_obtuse, fallback, per_corner)
    return v.new_zeros(v.shape[0]).index_add(0, f.reshape(-1), per_corner.reshape(-1))


def massmatrix(meshes: Meshes, kind: str = "voronoi") -> torch.Tensor:
    """(V, V) sparse diagonal mass matrix ``M = diag(vertex_areas)``; equals libigl's
    ``massmatrix`` of the same type."""
    return diagonal(vertex_areas(meshes, kind))


def face_massmatrix(meshes: Meshes, vector: bool = False) -> torch.Tensor:
    """Sparse diagonal of face areas: (F, F), or (3F, 3F) ``M_T ⊗ I_3`` with ``vector=True``."""
    area = face_areas(meshes.verts_packed(), meshes.faces_packed())
    return diagonal(area.repeat_interleave(3) if vector else area)
