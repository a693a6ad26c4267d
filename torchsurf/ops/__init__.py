"""Differentiable geometry and sparse differential operators on :class:`~torchsurf.Meshes`.

Sign convention: every Laplacian is ``D - W`` (positive semidefinite); see
:mod:`torchsurf.ops.laplacian`.
"""

from .curvature import (
                       angle_defect,
                       gaussian_curvature,
                       mean_curvature,
                       mean_curvature_normal,
)
from .geometry import (
                       corner_angles,
                       corner_cotangents,
                       dihedral_angles,
                       edge_lengths,
                       face_areas,
                       face_normals,
                       mean_edge_length,
                       obtuse_fraction,
                       vertex_normals,
)
from .gradient import divergence_operator, face_gradient, gradient_operator
from .graphs import mesh_graph
from .laplacian import (
                       cotan_edge_weights,
                       cotmatrix,
                       halfedge_weights,
                       laplacian,
                       stiffness_and_mass,
)
from .mass import face_massmatrix, massmatrix, vertex_areas
from .normal_jump import normal_jump_operator

__all__ = [
                       "angle_defect",
                       "corner_angles",
                       "corner_cotangents",
                       "cotan_edge_weights",
                       "cotmatrix",
                       "dihedral_angles",
                       "divergence_operator",
                       "edge_lengths",
                       "face_areas",
                       "face_gradient",
                       "face_massmatrix",
                       "face_normals",
                       "gaussian_curvature",
                       "gradient_operator",
                       "halfedge_weights",
                       "laplacian",
                       "massmatrix",
                       "mean_curvature",
                       "mean_curvature_normal",
                       "mean_edge_length",
                       "mesh_graph",
                       "normal_jump_operator",
                       "obtuse_fraction",
                       "stiffness_and_mass",
                       "vertex_areas",
                       "vertex_normals",
]
