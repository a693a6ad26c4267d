"""Discrete curvature: mean-curvature normal (thesis (1.25)) and angle-defect Gaussian curvature.

With outward-oriented faces, ``M^{-1} C V ≈ 2 H n`` (because ``Delta_S X = -2 H n`` and
``Delta_h = -M^{-1} C``), so ``H > 0`` on convex regions; a sphere of radius r has ``H = 1/r``.
Curvature is undefined on the boundary and at vertices no face uses: those vertices get NaN.
"""

from __future__ import annotations

import math

import torch

from ..linalg import spmm
from ..structures.meshes import Meshes, check_meshes
from .geometry import corner_angles, vertex_normals
from .laplacian import cotmatrix
from .mass import vertex_areas


def _mask_undefined(x: torch.Tensor, meshes: Meshes) -> torch.Tensor:
    """NaN at boundary and unreferenced vertices, where pointwise curvature is undefined."""
    topo = meshes.topology
    b = topo.is_boundary_vertex | ~topo.is_referenced
    b = b[:, None] if x.ndim == 2 else b
    return torch.where(b, torch.full_like(x, float("nan")), x)


def mean_curvature_normal(meshes: Meshes, mass: str = "voronoi") -> torch.Tensor:
    """(V, 3) ``K_i = (M^{-1} C V)_i ≈ 2 H_i n_i``; NaN on boundary vertices."""
    check_meshes(meshes, "mean_curvature_normal")
    v = meshes.verts_packed()
    area = vertex_areas(meshes, mass)
    k = spmm(cotmatrix(meshes), v) / torch.where(area > 0, area, torch.ones_like(area))[:, None]
    return _mask_undefined(k, meshes)


def mean_curvature(meshes: Meshes, mass: str = "voronoi") -> torch.Tensor:
    """(V,) signed mean curvature ``H_i = K_i . n_i / 2`` with area-weighted vertex normals
    (positive on convex regions of an outward-oriented surface); NaN on boundary vertices.
    The thesis' unsigned estimate is ``mean_curvature_normal(...).norm(dim=1) / 2``."""
    check_meshes(meshes, "mean_curvature")
    n = vertex_normals(meshes.verts_packed(), meshes.faces_packed(), "area")
    return 0.5 * (mean_curvature_normal(meshes, mass) * n).sum(1)


def angle_defect(meshes: Meshes) -> torch.Tensor:
    """(V,) integrated Gaussian curvature ``2 pi - sum of angles`` (``pi - sum`` on the boundary,
    the geodesic-curvature term). Summed over a closed mesh it is exactly ``2 pi chi``."""
    check_meshes(meshes, "angle_defect")
    f = meshes.faces_packed()
    total = corner_angles(meshes.verts_packed(), f)
    s = total.new_zeros(meshes.verts_packed().shape[0]).index_add(0, f.reshape(-1), total.reshape(-1))
    full = torch.where(meshes.topology.is_boundary_vertex, torch.full_like(s, math.pi), torch.full_like(s, 2 * math.pi))
    return full - s


def gaussian_curvature(meshes: Meshes, mass: str = "voronoi") -> torch.Tensor:
    """(V,) pointwise Gaussian curvature ``angle_defect / A_i`` (``1/r^2`` on a sphere); NaN on
    boundary and unreferenced vertices (the integrated :func:`angle_defect` is defined there)."""
    check_meshes(meshes, "gaussian_curvature")
    area = vertex_areas(meshes, mass)
    return _mask_undefined(angle_defect(meshes) / torch.where(area > 0, area, torch.ones_like(area)), meshes)
