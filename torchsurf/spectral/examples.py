"""Test shapes of the chapter made in code: the ~258-vertex sphere of Table 4.2 and shapes with
known parts for segmentation (a dumbbell, a three-lobed body). Each returns
``(verts (V, 3) float64, faces (F, 3) long[, part labels (V,) long])``."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..errors import InputError
from ..structures.primitives import icosphere, uv_sphere


def octahedron_sphere(levels: int = 3) -> tuple[Tensor, Tensor]:
    """Octahedron, each face split in 4 ``levels`` times, projected on the unit sphere:
    ``4^(levels+1) + 2`` vertices (258 for ``levels = 3``, the vertex count of the thesis's
    sphere, spec §6.1; the thesis's mesh itself is unknown)."""
    if levels < 0:
        raise InputError(f"levels must be >= 0, got {levels}")
    v = torch.tensor([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=torch.float64)
    f = torch.tensor([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    for _ in range(levels):
        e = torch.cat([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).sort(1).values
        uniq, inv = torch.unique(e, dim=0, return_inverse=True)
        mid = v.shape[0] + inv.reshape(3, -1)  # midpoint ids of edges (01, 12, 20) per face
        v = torch.cat([v, 0.5 * (v[uniq[:, 0]] + v[uniq[:, 1]])])
        a, b, c = f.T
        ab, bc, ca = mid
        f = torch.cat([torch.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return v / v.norm(dim=1, keepdim=True), f


def dumbbell(n_lat: int = 31, n_lon: int = 32, length: float = 2.0, neck: float = 0.15,
             width: float = 0.25) -> tuple[Tensor, Tensor, Tensor]:
    """Two round lobes along ``z`` joined by a narrow neck at ``z = 0``: a UV sphere stretched
    to half-length ``length`` with its radius scaled by ``1 - (1 - neck) exp(-(z / width)²)``.
    Labels: 0 for ``z < 0``, 1 for ``z > 0`` (odd ``n_lat``: no ring at ``z = 0``)."""
    if not 0 < neck < 1:
        raise InputError(f"neck must lie in (0, 1), got {neck}")
    v, f = uv_sphere(n_lat, n_lon)
    z = v[:, 2] * length
    scale = 1 - (1 - neck) * torch.exp(-(z / (width * length)) ** 2)
    out = torch.stack([v[:, 0] * scale, v[:, 1] * scale, z], 1)
    return out, f, (z > 0).long()


def three_lobes(subdivisions: int | tuple[int, int] = 3, reach: float = 1.6,
                sharpness: float = 6.0) -> tuple[Tensor, Tensor, Tensor]:
    """A star of three lobes in the ``xy``-plane, 120° apart: a unit sphere whose radius in
    direction ``u`` is ``0.35 + reach * sum_k max(<u, d_k>, 0)^sharpness``. Label of a vertex:
    the lobe direction ``d_k`` closest to it. ``subdivisions``: an icosphere's levels
    (``10 * 4^levels + 2`` vertices: 10,242 at 5), or ``(n_lat, n_lon)`` of a UV sphere (poles on
    ``z``, away from the lobes) for sizes between (``(224, 448)``: 99,906 vertices)."""
    v, f = uv_sphere(*subdivisions) if isinstance(subdivisions, tuple) else icosphere(subdivisions)
    ang = torch.tensor([0.0, 2 * math.pi / 3, 4 * math.pi / 3], dtype=torch.float64)
    d = torch.stack([torch.cos(ang), torch.sin(ang), torch.zeros(3, dtype=torch.float64)], 1)
    cos = v @ d.T
    radius = 0.35 + reach * cos.clamp_min(0).pow(sharpness).sum(1)
    return v * radius[:, None], f, cos.argmax(1)
