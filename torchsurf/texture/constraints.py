"""Soft constraints ``C = {(k_i, j_i)}`` and their targets ``v̄`` (thesis §3.2.2, spec §4.1, §7 step 6).

``m = floor(n_I r / 100)`` interior vertices ``k`` of ``P`` are drawn without replacement from a
seeded generator (``n_I`` counts the interior vertices of ``P`` only: boundary vertices are
fixed anyway). Each takes the interior texture vertex ``j`` nearest to it in ``Omega``; a
texture vertex chosen twice keeps its nearest pair. The target is thesis (3.15)

    v̄_j = p_k + d^x_j t_k + d^y_j b_k + d^z_j ñ_k,

with ``ñ_k`` the area-weighted vertex normal of ``M_I``, ``t_k`` the unit tangent push-forward of
the ``Omega`` u-axis through ``P``'s parametrisation and ``b_k = ñ_k x t_k``; ``d_j`` is the
texture displacement in the frame built the same way on the flat rest grid (normal ``+z``), with
the height ``d^z`` measured from the mean height of ``b_S``. For a height field ``d = (0, 0, h)``
this is thesis (3.12), ``v̄_j = p_k + (h_j - h̄_b) ñ_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from scipy.spatial import cKDTree

from ..errors import InputError


@dataclass(frozen=True)
class ConstraintSet:
    """The pairs of ``C`` after deduplication, sorted by texture vertex.

    Attributes:
        patch_vertex: (m,) long base ids ``k_i`` (interior vertices of ``P``).
        texture_vertex: (m,) long texture ids ``j_i`` (interior vertices of ``M_S``), distinct.
        targets: (m, 3) ``v̄_{j_i}``.
        distance: (m,) distance of the pair in ``Omega``.
        drawn: number of patch vertices drawn, ``floor(n_I r / 100)`` (>= m).
    """

    patch_vertex: torch.Tensor
    texture_vertex: torch.Tensor
    targets: torch.Tensor
    distance: torch.Tensor
    drawn: int


def draw_count(n_interior: int, rate: float) -> int:
    """``m = floor(n_I r / 100)`` for a rate ``r`` in ``[0, 100]`` percent."""
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 <= rate <= 100:
        raise InputError(f"rate must be a percentage in [0, 100], got {rate!r}")
    return int(n_interior * rate // 100)


def nearest_pairs(uv_drawn: torch.Tensor, uv_candidates: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For each point (m, 2) the index of the nearest candidate (c, 2) and the distance."""
    dist, idx = cKDTree(uv_candidates.numpy()).query(uv_drawn.numpy())
    return torch.as_tensor(idx, dtype=torch.long).reshape(-1), torch.as_tensor(dist).reshape(-1)


def dedup_pairs(k: torch.Tensor, j: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """(m',) positions into the pairs that keep, for every distinct ``j``, its nearest pair
    (the earlier one on a tie), sorted by ``j``."""
    by_dist = torch.sort(dist, stable=True).indices
    order = by_dist[torch.sort(j[by_dist], stable=True).indices]
    js = j[order]
    first = torch.ones_like(js, dtype=torch.bool)
    first[1:] = js[1:] != js[:-1]
    return order[first]


def tangent_frames(verts: torch.Tensor, faces: torch.Tensor, uv: torch.Tensor, normals: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-vertex frames ``(t, b)`` (V, 3) each: ``t`` the area-weighted mean of the per-face
    ``dX/du`` of the map ``uv -> verts``, projected on the plane orthogonal to ``normals`` (V, 3)
    and normalised; ``b = n x t``. Vertices that no face uses get zero vectors."""
    p, q = verts[faces], uv[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    u1, u2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    det = u1[:, 0] * u2[:, 1] - u2[:, 0] * u1[:, 1]
    du = (e1 * u2[:, 1:2] - e2 * u1[:, 1:2]) / torch.where(det != 0, det, 1.0)[:, None]
    area = 0.5 * torch.linalg.cross(e1, e2, dim=1).norm(dim=1)
    acc = verts.new_zeros(verts.shape).index_add_(0, faces.reshape(-1), (area[:, None] * du).repeat_interleave(3, 0))
    t = acc - (acc * normals).sum(1, keepdim=True) * normals
    length = t.norm(dim=1, keepdim=True)
    t = torch.where(length > 0, t / length.clamp(min=torch.finfo(t.dtype).tiny), torch.zeros_like(t))
    return t, torch.linalg.cross(normals, t, dim=1)


def local_displacement(displacement: torch.Tensor, t: torch.Tensor, b: torch.Tensor, n: torch.Tensor,
                       loop: torch.Tensor) -> torch.Tensor:
    """(n_S, 3) texture displacement in its own frame, ``(<d, t>, <d, b>, <d, n> - h̄_b)`` with
    ``h̄_b`` the mean height over the boundary ``loop`` (spec §7 step 6 [D])."""
    local = torch.stack([(displacement * t).sum(1), (displacement * b).sum(1), (displacement * n).sum(1)], 1)
    local[:, 2] -= local[loop, 2].mean()
    return local


def select_constraints(interior: torch.Tensor, uv_interior: torch.Tensor, uv_texture: torch.Tensor,
                       texture_free: torch.Tensor, rate: float, seed: int) -> tuple[torch.Tensor, torch.Tensor,
                                                                                     torch.Tensor, int]:
    """Draw the pairs of ``C`` (before the targets).

    Args:
        interior: (n_I,) base ids of the interior vertices of ``P``; uv_interior: (n_I, 2).
        uv_texture: (n_S, 2); texture_free: (n_S,) bool, the texture's interior vertices.
        rate: ``r`` in percent; seed: seed of the draw.
    Returns:
        k (m,), j (m,), distance (m,) after deduplication, and the number drawn.
    """
    m = draw_count(interior.shape[0], rate)
    pick = torch.randperm(interior.shape[0], generator=torch.Generator().manual_seed(int(seed)))[:m]
    free = torch.nonzero(texture_free).reshape(-1)
    if m == 0 or free.numel() == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty, uv_texture.new_zeros(0), m
    idx, dist = nearest_pairs(uv_interior[pick], uv_texture[free])
    k, j = interior[pick], free[idx]
    keep = dedup_pairs(k, j, dist)
    return k[keep], j[keep], dist[keep], m


def constraint_targets(p: torch.Tensor, normal: torch.Tensor, t: torch.Tensor, b: torch.Tensor,
                       d_local: torch.Tensor) -> torch.Tensor:
    """(m, 3) thesis (3.15): ``p + d^x t + d^y b + d^z n`` for rows (m, 3) of positions, the
    patch frame and the local texture displacements."""
    return p + d_local[:, :1] * t + d_local[:, 1:2] * b + d_local[:, 2:] * normal
