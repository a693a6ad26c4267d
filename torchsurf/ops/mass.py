"""Vertex areas and mass matrices (the ``A_i`` of thesis (1.23))."""

from __future__ import annotations

import torch

from ..errors import InputError
from ..structures.meshes import Meshes, check_meshes
from .assembly import diagonal
from .cotan import KINDS, cotan_pass
from .geometry import face_areas


def vertex_areas(meshes: Meshes, kind: str = "voronoi") -> torch.Tensor:
    """(V,) area of each vertex's cell; the cells of a mesh sum to its total area.

    Args:
        kind: ``"voronoi"`` — Meyer et al. mixed area (libigl ``MASSMATRIX_TYPE_VORONOI``): the
            circumcentric Voronoi share on non-obtuse faces, ``A/2`` to the obtuse corner and
            ``A/4`` to the others on obtuse faces (always positive); ``"barycentric"`` — a
            third of each incident face; ``"circumcentric"`` — the pure Voronoi formula on
            every face (can be negative; for tests).
    """
    check_meshes(meshes, "vertex_areas")
    if kind not in KINDS:
        raise InputError(f"mass kind must be one of {KINDS}, got {kind!r}")
    return cotan_pass(meshes, edge_weights=False, mass=kind)[1]


def massmatrix(meshes: Meshes, kind: str = "voronoi") -> torch.Tensor:
    """(V, V) sparse diagonal mass matrix ``M = diag(vertex_areas)``; equals libigl's
    ``massmatrix`` of the same type."""
    check_meshes(meshes, "massmatrix")
    return diagonal(vertex_areas(meshes, kind))


def face_massmatrix(meshes: Meshes, vector: bool = False) -> torch.Tensor:
    """Sparse diagonal of face areas: (F, F), or (3F, 3F) ``M_T ⊗ I_3`` with ``vector=True``."""
    check_meshes(meshes, "face_massmatrix")
    area = face_areas(meshes.verts_packed(), meshes.faces_packed())
    return diagonal(area.repeat_interleave(3) if vector else area)
