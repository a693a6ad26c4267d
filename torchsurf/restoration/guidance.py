"""Noise-robust guidance for the denoiser, from the noisy mesh alone.

* :func:`feature_gate`: the sharp-edge mask ``M_E`` from a guidance field. The sharp-edge test
  (thesis eq. 2.3) on noisy normals passes most edges of a noisy mesh (every dihedral angle is
  noisy), so the penalty ``phi`` acts everywhere and smooth parts come out faceted. On a
  bilaterally filtered normal field (Zheng et al. 2011; guided normal filtering uses such a
  guidance field too) the smooth parts are smooth and the creases stay, a little rounded: the
  band of edges around its creases is the mask.
* :func:`folded_fraction`: the share of faces turned over against a smooth reference, the
  MSAE-free measure of the safeguard in :func:`~torchsurf.restoration.restore`.
"""

from __future__ import annotations

import math

import torch

from ..errors import InputError
from ..ops.geometry import face_normals, per_mesh_mean
from ..structures.meshes import Meshes, check_meshes
from .baselines import filter_face_normals


@torch.no_grad()
def feature_gate(meshes: Meshes, threshold_deg: torch.Tensor, iterations: int = 20, rings: int = 1) -> torch.Tensor:
    """(E,) bool over ``meshes.topology.edges``: the band of edges around the guidance creases.

    An interior edge is in the band when both its ends lie within ``rings`` rings of an end of a
    guidance crease: an edge whose bilaterally filtered normals (:func:`filter_face_normals`,
    ``iterations`` passes, GuidedDenoising's widths) differ by more than its threshold.

    Args:
        meshes: the noisy batch.
        threshold_deg: (E,) per-edge threshold in degrees (a mesh's ``threshold`` on its
            edges), or one number for all.
    """
    check_meshes(meshes, "feature_gate")
    n_edges = meshes.topology.n_edges
    threshold_deg = torch.as_tensor(threshold_deg, dtype=meshes.dtype, device=meshes.device)
    if threshold_deg.dim() > 1 or threshold_deg.numel() not in (1, n_edges):
        raise InputError(f"feature_gate: threshold_deg must be one number or one per edge ({n_edges}), "
                         f"got shape {tuple(threshold_deg.shape)}")
    threshold_deg = threshold_deg.reshape(-1).expand(n_edges)
    if isinstance(rings, bool) or not isinstance(rings, int) or rings < 0:
        raise InputError(f"feature_gate: rings must be an integer >= 0, got {rings!r}")
    normals = filter_face_normals(meshes, iterations)
    topo = meshes.topology
    ef, edges = topo.edge_faces, topo.edges
    interior = ef[:, 1] >= 0
    cos = (normals[ef[:, 0]] * normals[ef[:, 1].clamp(min=0)]).sum(1).clamp(-1, 1)
    crease = interior & (torch.acos(cos) > threshold_deg * (math.pi / 180))
    near = torch.zeros(meshes.verts_packed().shape[0], dtype=torch.bool, device=edges.device)
    near[edges[crease].reshape(-1)] = True
    for _ in range(rings):
        grown = near.clone()
        grown[edges[:, 1][near[edges[:, 0]]]] = True
        grown[edges[:, 0][near[edges[:, 1]]]] = True
        near = grown
    return near[edges[:, 0]] & near[edges[:, 1]]


def folded_fraction(verts: torch.Tensor, faces: torch.Tensor, reference: torch.Tensor, face_batch: torch.Tensor,
                    n_meshes: int) -> torch.Tensor:
    """(B,) share of each mesh's faces whose normal points against ``reference`` (F, 3)."""
    folded = (face_normals(verts, faces) * reference).sum(1) < 0
    return per_mesh_mean(folded.to(verts.dtype), face_batch, n_meshes)
