"""Differentiable geometry and sparse differential operators on :class:`~torchsurf.Meshes`.

Sign convention: every Laplacian is ``D - W`` (positive semidefinite); see
:mod:`torchsurf.ops.laplacian`.
"""

from .curvature import angle_defect, gaussian_curvature, mean_curvature, mean_curvature_normal
from .geometry import (corner_angles, corner_cotangents, dihedral_angles, edge_lengths, face_areas,
                       face_normals, mean_edge_length, obtuse_fraction, vertex_normals)
from .gradient import divergence_operator, face_gradient, gradient_operator
from .laplacian import cotan_edge_weights, cotmatrix, halfedge_weights, laplacian, stiffness_and_mass
from .mass import face_massmatrix, massmatrix, vertex_areas
from .normal_jump import normal_jump_operator

__all__ = [
    "angle_defect", "gaussian_curvature", "mean_curvature", "mean_curvature_normal", "corner_angles",
    "corner_cotangents", "dihedral_angles", "edge_lengths", "face_areas", "face_normals",
    "mean_edge_length", "obtuse_fraction", "vertex_normals", "divergence_operator", "face_gradient", "gradient_operator",
    "cotan_edge_weights", "cotmatrix", "halfedge_weights", "laplacian", "stiffness_and_mass", "face_massmatrix", "massmatrix",
    "vertex_areas", "normal_jump_operator",
]
