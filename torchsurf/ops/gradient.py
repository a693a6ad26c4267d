"""Per-face gradient and vertex divergence of piecewise-linear fields (spec §3.7).

For face ``(i, j, k)`` with unit normal ``N``, area ``A`` and the edge opposite each corner
taken counter-clockwise (``e_i = v_k - v_j``): ``(grad f)_f = sum_m f_m (N x e_m) / (2A)``.
The integrated divergence is ``Div = -G^T (M_T ⊗ I_3)``, so that ``-Div G = G^T M_T G = C``.
"""

from __future__ import annotations

import torch

from ..structures.meshes import Meshes, check_meshes
from ..structures.topology import next_corner, prev_corner
from .assembly import divergence_pattern, gradient_pattern
from .geometry import face_areas, face_normals


def gradient_coefficients(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F, 3 corners, 3 xyz) hat-function gradients ``N x e_c / (2A)``; zero on zero-area faces."""
    p = verts[faces]
    e = prev_corner(p) - next_corner(p)  # edge opposite corner c
    n = face_normals(verts, faces)
    area = face_areas(verts, faces)
    area = torch.where(area > 0, area, torch.ones_like(area))  # zero-area faces: n = 0, gradient 0
    return torch.linalg.cross(n[:, None, :].expand_as(e), e, dim=-1) / (2 * area[:, None, None])


def face_gradient(meshes: Meshes, values: torch.Tensor) -> torch.Tensor:
    """Gradient of per-vertex ``values`` (V,) or (V, k): (F, 3) or (F, 3, k), constant per face."""
    check_meshes(meshes, "face_gradient")
    f = meshes.faces_packed()
    g = gradient_coefficients(meshes.verts_packed(), f)
    vals = values[f]  # (F, 3) or (F, 3, k)
    if vals.ndim == 2:
        return (g * vals[..., None]).sum(1)
    return torch.einsum("fcx,fck->fxk", g, vals)


def gradient_operator(meshes: Meshes) -> torch.Tensor:
    """(3F, V) sparse COO ``G``; row ``3f + x`` is the ``x`` component on face ``f``."""
    check_meshes(meshes, "gradient_operator")
    topo = meshes.topology
    g = gradient_coefficients(meshes.verts_packed(), topo.faces)
    return gradient_pattern(topo).build(g.reshape(-1))


def divergence_operator(meshes: Meshes) -> torch.Tensor:
    """(V, 3F) sparse COO integrated divergence ``Div = -G^T (M_T ⊗ I_3)``; pointwise
    divergence is ``M^{-1} Div``."""
    check_meshes(meshes, "divergence_operator")
    topo = meshes.topology
    v = meshes.verts_packed()
    g = gradient_coefficients(v, topo.faces) * face_areas(v, topo.faces)[:, None, None]
    return divergence_pattern(topo).build(-g.reshape(-1))
