"""Closed one-rings as padded ``(n, K)`` arrays, and the ring normal of MVE (thesis (1.34))."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..ops.geometry import _safe_sqrt
from ..structures.topology import Topology


def closed_ring_vertices(topo: Topology) -> torch.Tensor:
    """(V,) bool: manifold vertices whose one-ring is a closed polygon of >= 3 neighbours."""
    ok = topo.is_referenced & ~topo.is_boundary_vertex & (topo.valence >= 3)
    ok[topo.non_manifold_vertices] = False
    ok[topo.edges[topo.edge_face_count > 2].reshape(-1)] = False
    return ok


@dataclass(frozen=True)
class PaddedRings:
    """Counter-clockwise one-rings of ``n`` vertices, padded to the largest valence ``K``.

    Attributes:
        center: (n,) long vertex ids.
        neighbor: (n, K) long ring in counter-clockwise order about the outward normal; the
            padding repeats the first neighbour (so gathers stay valid) and is off in ``mask``.
        mask: (n, K) bool, real ring entries.
        nxt: (n, K) long position of the next neighbour in the cyclic ring (padding: itself).
        slot: (n, K) long half-edge slot ``center -> neighbor`` of the topology.
    """

    center: torch.Tensor
    neighbor: torch.Tensor
    mask: torch.Tensor
    nxt: torch.Tensor
    slot: torch.Tensor


def padded_rings(topo: Topology, center: torch.Tensor) -> PaddedRings:
    """Padded closed rings of the vertices ``center`` (n,) (all with closed rings)."""
    ptr, idx = topo.one_rings
    dev = center.device
    start, size = ptr[center], ptr[center + 1] - ptr[center]
    k_max = int(size.max()) if center.numel() else 0
    pos = torch.arange(k_max, device=dev)[None, :]
    mask = pos < size[:, None]
    flat = torch.where(mask, start[:, None] + pos, start[:, None])
    neighbor = idx[flat]
    nxt = torch.where(mask, torch.where(pos + 1 < size[:, None], pos + 1, 0), pos)
    lo = torch.minimum(center[:, None], neighbor)
    hi = torch.maximum(center[:, None], neighbor)
    keys = topo.edges[:, 0] * topo.n_verts + topo.edges[:, 1]  # sorted: edges are lexicographic
    edge = torch.searchsorted(keys, lo * topo.n_verts + hi)
    slot = 2 * edge + (center[:, None] != lo).long()
    return PaddedRings(center, neighbor, mask, nxt, slot)


def ring_normal(ring: torch.Tensor, mask: torch.Tensor, nxt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Ring centroid and MVE normal (1.34) of padded rings, over any leading dims.

    ``m_i = sum_j (v_j - l_i) x (v_{j+1} - l_i)`` (twice the ring's vector area; the centroid
    cancels for a closed ring but keeps the sum well conditioned far from the origin). Padding
    entries are their own successor, so their cross products vanish exactly.

    Args:
        ring: (..., K, 3) neighbour positions; mask: (..., K) bool; nxt: (..., K) long.

    Returns:
        centroid (..., 3) ``l_i``; normal (..., 3) ``m_i / |m_i|`` (zero where ``m_i = 0``).
    """
    centroid, normal, _ = ring_normal_parts(ring, mask, nxt)
    return centroid, normal


def ring_normal_parts(ring: torch.Tensor, mask: torch.Tensor, nxt: torch.Tensor):
    """:func:`ring_normal` and the length ``|m_i|`` (...,) it divided by (what its derivative needs)."""
    # per-coordinate (..., K) slabs: reductions over K and 3-vector algebra on whole slabs run
    # several times faster on the CPU than sums over a trailing dimension of size 3
    m = mask.to(ring.dtype)
    count = m.sum(-1)
    coords = ring.unbind(-1)
    centroid = [(c * m).sum(-1) / count for c in coords]
    qx, qy, qz = (c - l[..., None] for c, l in zip(coords, centroid))
    px, py, pz = (q.gather(-1, nxt) for q in (qx, qy, qz))
    area = ((qy * pz - qz * py).sum(-1), (qz * px - qx * pz).sum(-1), (qx * py - qy * px).sum(-1))
    length = _safe_sqrt(area[0] * area[0] + area[1] * area[1] + area[2] * area[2])
    inverse = torch.where(length > 0, 1 / length.clamp(min=torch.finfo(ring.dtype).tiny), 0.0)
    return torch.stack(centroid, -1), torch.stack([a * inverse for a in area], -1), length
