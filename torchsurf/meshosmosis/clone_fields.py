"""The data of the cloning osmosis on ``C_Omega`` (spec §1.5-§1.8): reference functions
(7.7)/(7.8), the partition (7.9), the positivity offset (7.10), the drift (7.11) and the initial
data (7.12).

Classes are ``EXT = 0``, ``TR = 1``, ``INT = 2``: with ``r`` the BFS hop distance from
``dOmega`` in the mixed graph, Ext is ``r < n_ext``, Tr ``n_ext <= r < n_ext + n_tr``, Int the
rest. ``n_tr >= 1`` keeps Ext and Int apart, so every edge is Ext-Ext, Int-Int or touches Tr.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..osmosis.drift import canonical_theta
from ..structures.graphs import hop_distance
from ..structures.topology import Topology
from .clone_mix import MixedTriangulation, locate_points
from .clone_square import SquareMap

EXT, TR, INT = 0, 1, 2
OFFSETS = ("min", "auto", "none")


def piecewise_linear(mix: MixedTriangulation, ids: torch.Tensor, square: SquareMap, verts: torch.Tensor
                     ) -> torch.Tensor:
    """(n, 3) the map ``X~`` of a patch (its ``square`` parametrisation, 3-D ``verts`` (n_v, 3))
    at every node of ``mix``: exact at the patch's own nodes (``ids >= 0``), the barycentric
    combination in the containing triangle of the *original* parametric mesh elsewhere."""
    out = verts.new_zeros(mix.uv.shape[0], 3)
    own = ids >= 0
    out[own] = verts[ids[own]]
    other = torch.nonzero(~own).reshape(-1)
    if other.numel():
        face, bary = locate_points(mix.uv[other], square.uv, square.faces)
        out[other] = (bary[:, :, None] * verts[square.faces[face]]).sum(1)
    return out


def ring_distance(faces: torch.Tensor, n: int) -> torch.Tensor:
    """(n,) long BFS hop distance of every vertex of a disk mesh ``faces`` (F, 3) from its
    boundary (0 on the boundary)."""
    topo = Topology(faces, n)
    return hop_distance(topo.edges, n, topo.is_boundary_vertex)


def partition(rings: torch.Tensor, n_ext: int, n_tr: int) -> torch.Tensor:
    """(n,) long classes ``EXT / TR / INT`` from the ring distances (n,) (spec §1.6 [D])."""
    if n_ext < 1 or n_tr < 1:
        raise InputError(f"the partition needs n_ext >= 1 and n_tr >= 1 (n_tr = 0 would join Ext to Int), got "
                         f"n_ext={n_ext}, n_tr={n_tr}")
    return (rings >= n_ext).long() + (rings >= n_ext + n_tr).long()


def positivity_offset(points: torch.Tensor, mode: str = "min", eps: float = 1e-3) -> torch.Tensor:
    """(3,) the offset ``m`` of (7.10) from the aligned input positions ``points`` (k, 3).

    ``"min"``: ``m_c = min_c - eps * range`` (``range`` the largest per-axis extent), so every
    value of ``u - m`` is at least ``eps * range``; ``"auto"``: the same, but ``m_c = 0`` on an
    axis that is already positive; ``"none"``: ``m = 0``.
    Raises:
        InputError: ``"none"`` with a coordinate ``<= 0`` (osmosis needs positive data).
    """
    if mode not in OFFSETS:
        raise InputError(f"offset must be one of {OFFSETS}, got {mode!r}")
    lo = points.min(0).values
    if mode == "none":
        if bool((lo <= 0).any()):
            axis = "xyz"[int(torch.nonzero(lo <= 0)[0])]
            raise InputError(f"offset='none' but the {axis} coordinates reach {float(lo.min()):g} <= 0; osmosis needs "
                             "positive data: use offset='min' or 'auto'")
        return torch.zeros_like(lo)
    span = float((points.max(0).values - lo).max())
    m = lo - eps * (span if span > 0 else 1.0)
    return torch.where(lo > 0, torch.zeros_like(m), m) if mode == "auto" else m


def clone_theta(u_roi: torch.Tensor, u_patch: torch.Tensor, classes: torch.Tensor, edges: torch.Tensor
                ) -> torch.Tensor:
    """(C, E) edge drift (7.11) in the core's ``theta`` convention: canonical from ``u_roi``
    (n, C) > 0 on Ext-Ext edges, from ``u_patch`` (n, C) > 0 on Int-Int edges, their average on
    edges touching Tr; ``edges`` (2, E). ``|theta| < 1`` (P2) and antisymmetric (P1)."""
    a, b = canonical_theta(u_roi.T, edges), canonical_theta(u_patch.T, edges)
    cp, cq = classes[edges[0]], classes[edges[1]]
    ext = (cp == EXT) & (cq == EXT)
    inner = (cp == INT) & (cq == INT)
    return torch.where(ext, a, torch.where(inner, b, 0.5 * (a + b)))


def initial_data(u_roi: torch.Tensor, u_patch: torch.Tensor, classes: torch.Tensor) -> torch.Tensor:
    """(n, C) ``u0 = u_ROI chi_Ext + u_P (1 - chi_Ext)`` (7.12)."""
    return torch.where((classes == EXT)[:, None], u_roi, u_patch)
