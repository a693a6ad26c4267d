"""Row-normalised operators ``I - W`` and projected (signed) mean-value weights.

Shared by the three descriptors (thesis §1.2.3, spec ch. 3 §1-§2). Raw weights live on the
half-edge slots of :class:`~torchsurf.structures.Topology` (slot ``2e``: ``edges[e,0] ->
edges[e,1]``, ``2e+1`` the reverse); a row of ``W`` holds the slots leaving one vertex.
"""

from __future__ import annotations

import torch

from ..ops.assembly import vertex_pattern
from ..ops.geometry import _safe_norm, face_corners, gather_rows
from ..structures.topology import Topology, prev_corner

#: A row falls back to uniform weights when its sum is ``<= FALLBACK_RTOL * sum_j |w̄_ij|``
#: (cotangent rows of obtuse fans), or, for signed mean-value weights, when its absolute sum
#: is: those reproduce ``v_i`` for any nonzero sum, negative ones (folded projected rings) too.
FALLBACK_RTOL = 1e-10


def slot_origin(topo: Topology) -> torch.Tensor:
    """(2E,) long: origin vertex of every half-edge slot."""
    return topo.edges.reshape(-1)


def row_normalize(raw: torch.Tensor, topo: Topology, signed: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalise raw slot weights so that each vertex's outgoing weights sum to one.

    Args:
        raw: (2E,) raw weights ``w̄`` per half-edge slot.
        signed: the weights are signed mean-value weights (fall back on ``|sum|`` only).

    Returns:
        w: (2E,) ``w̄_ij / sum_k w̄_ik``; rows whose sum (``signed``: absolute sum) is
        ``<= FALLBACK_RTOL * sum |w̄|`` get uniform weights ``1 / d_i`` instead (spec §1: the
        cotangent fallback; §2.4: the guard on ``sum_k w̄_ik -> 0``).
        fallback: (V,) bool, the rows that fell back. Vertices without edges are never marked.
    """
    origin = slot_origin(topo)
    n = topo.n_verts
    total = raw.new_zeros(n).index_add(0, origin, raw)
    size = raw.new_zeros(n).index_add(0, origin, raw.abs())
    degree = torch.bincount(origin, minlength=n).to(raw.dtype)
    fallback = ((total.abs() if signed else total) <= FALLBACK_RTOL * size) & (degree > 0)
    raw = torch.where(fallback[origin], torch.ones_like(raw), raw)
    total = torch.where(fallback, degree, total)
    return raw / torch.where(total != 0, total, torch.ones_like(total))[origin], fallback


def identity_minus(w: torch.Tensor, topo: Topology) -> torch.Tensor:
    """(V, V) coalesced COO ``I - W`` from normalised slot weights ``w`` (2E,); vertices
    without edges get an all-zero row (they have no descriptor and must be fixed)."""
    has_edges = torch.bincount(slot_origin(topo), minlength=topo.n_verts) > 0
    return vertex_pattern(topo).build(torch.cat([has_edges.to(w.dtype), -w]))


def signed_half_tan(a: torch.Tensor, b: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
    """(...,) ``tan(theta / 2)`` of the angle from ``a`` to ``b`` (..., 3), signed about ``normal``.

    ``<n, a x b> / (|a||b| + a.b)`` (spec §2.4): negative for a clockwise wedge, which keeps
    mean-value reproduction exact on projected rings that are not star-shaped. The
    denominator vanishes only for a straight angle; it is floored at ``eps |a||b|`` there, so
    the weight stays finite (and reproduction is lost at that vertex only).
    """
    lab = _safe_norm(a) * _safe_norm(b)
    den = lab + (a * b).sum(-1)
    floor = torch.finfo(a.dtype).eps * lab
    den = torch.where(den > floor, den, floor)
    num = (normal * torch.linalg.cross(a, b, dim=-1)).sum(-1)
    return torch.where(den > 0, num / torch.where(den > 0, den, torch.ones_like(den)), torch.zeros_like(den))


def projected_mean_value_weights(verts: torch.Tensor, topo: Topology, normals: torch.Tensor) -> torch.Tensor:
    """(2E,) raw Floater weights of each vertex's ring projected on the plane normal to its normal.

    ``w̄_ij = (tan(gamma_ij / 2) + tan(delta_ij / 2)) / |N_i (v_j - v_i)|`` with
    ``N_i = I - n_i n_i^T`` and the signed angles at ``v_i`` of the two projected wedges on
    edge ``(i, j)`` (spec §2.2 for NCC, §2.3 item 3 for MVE: both planes give the same
    projected edge vectors ``N_i (v_j - v_i)``). Evaluated per corner, so open (boundary)
    fans use the corners they have.

    Args:
        verts: (V, 3) positions; normals: (V, 3) unit normals (zero rows: no projection).
    """
    a, b = face_corners(verts, topo.faces)  # (F, 3, 3): v_{c+1} - v_c, v_{c+2} - v_c
    n = gather_rows(normals, topo.faces)
    a = a - (a * n).sum(-1, keepdim=True) * n
    b = b - (b * n).sum(-1, keepdim=True) * n
    t = signed_half_tan(a, b, n)
    la, lb = _safe_norm(a), _safe_norm(b)
    tiny = torch.finfo(verts.dtype).tiny  # an edge along the normal: huge but finite weight
    raw = verts.new_zeros(2 * topo.n_edges)
    raw.index_add_(0, topo.halfedge_slot.reshape(-1), (t / la.clamp(min=tiny)).reshape(-1))
    raw.index_add_(0, (prev_corner(topo.halfedge_slot) ^ 1).reshape(-1), (t / lb.clamp(min=tiny)).reshape(-1))
    return raw

