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


def geodesic_sphere(frequency: int) -> tuple[Tensor, Tensor]:
    """Icosahedron with every face cut into ``frequency²`` triangles, projected on the unit sphere:
    ``10 frequency² + 2`` vertices (an icosphere of ``l`` levels has the count of frequency ``2^l``), for sizes
    between the icosphere levels (100,002 vertices at frequency 100)."""
    if frequency < 1:
        raise InputError(f"frequency must be >= 1, got {frequency}")
    v0, f0 = icosphere(0)
    n = frequency
    i, j = torch.meshgrid(torch.arange(n + 1), torch.arange(n + 1), indexing="ij")
    keep = (i + j) <= n
    i, j = i[keep], j[keep]  # barycentric grid of one face, (n+1)(n+2)/2 points
    local = torch.full((n + 1, n + 1), -1, dtype=torch.long)
    local[i, j] = torch.arange(i.shape[0])
    a, b = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    up = (a + b) <= n - 1
    down = (a + b) <= n - 2
    tri = torch.cat([torch.stack([local[a[up], b[up]], local[a[up] + 1, b[up]], local[a[up], b[up] + 1]], 1),
                     torch.stack([local[a[down] + 1, b[down]], local[a[down] + 1, b[down] + 1],
                                  local[a[down], b[down] + 1]], 1)])
    # point = (wA A + wB B + wC C) / n summed in the order of the corners' ids, so that the points on
    # an edge shared by two faces come out bit-identical and merge exactly
    order = f0.argsort(1)
    ids = f0.gather(1, order)  # (20, 3) sorted corner ids
    weights = torch.stack([n - i - j, i, j]).double()  # (3, P) barycentric weights times n
    w = weights[order]  # (20, 3, P): weight of each sorted corner
    pts = sum(w[:, k, :, None] * v0[ids[:, k]][:, None, :] for k in range(3)).reshape(-1, 3) / n
    pts = pts / pts.norm(dim=1, keepdim=True)
    _, inverse = torch.unique(pts, dim=0, return_inverse=True)
    verts = torch.zeros(int(inverse.max()) + 1, 3, dtype=torch.float64).index_copy_(0, inverse, pts)
    faces = inverse[(tri[None] + (i.shape[0] * torch.arange(f0.shape[0]))[:, None, None]).reshape(-1, 3)]
    return verts, faces


def three_lobes(subdivisions: int = 3, reach: float = 1.6, sharpness: float = 6.0,
                frequency: int | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """A star of three lobes in the ``xy``-plane, 120° apart: a unit sphere whose radius in
    direction ``u`` is ``0.35 + reach * sum_k max(<u, d_k>, 0)^sharpness``. Label of a vertex:
    the lobe direction ``d_k`` closest to it. The sphere: an icosphere of ``subdivisions``
    levels (10,242 vertices at 5), or with ``frequency`` a :func:`geodesic_sphere`."""
    v, f = icosphere(subdivisions) if frequency is None else geodesic_sphere(frequency)
    ang = torch.tensor([0.0, 2 * math.pi / 3, 4 * math.pi / 3], dtype=torch.float64)
    d = torch.stack([torch.cos(ang), torch.sin(ang), torch.zeros(3, dtype=torch.float64)], 1)
    cos = v @ d.T
    radius = 0.35 + reach * cos.clamp_min(0).pow(sharpness).sum(1)
    return v * radius[:, None], f, cos.argmax(1)
