"""Parametric test surfaces (thesis §1.1: tessellation of a parametric domain).

Each function returns ``(verts, faces)``: (V, 3) float64 and (F, 3) long tensors with outward
(counter-clockwise seen from outside) orientation.
"""

from __future__ import annotations

import math

import torch

from ..errors import InputError


def icosphere(subdivisions: int = 3, radius: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Loop-subdivided icosahedron projected on the sphere of ``radius``: 20·4^s faces."""
    import trimesh

    if subdivisions < 0:
        raise InputError(f"subdivisions must be >= 0, got {subdivisions}")
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    v = torch.as_tensor(m.vertices, dtype=torch.float64)
    v = radius * v / v.norm(dim=1, keepdim=True)
    return v, torch.as_tensor(m.faces, dtype=torch.long)


def _grid_faces(nu: int, nv: int, wrap_u: bool, wrap_v: bool) -> torch.Tensor:
    """Two triangles per cell of an (nu x nv) vertex grid, index ``u * nv + v``."""
    cu = nu if wrap_u else nu - 1
    cv = nv if wrap_v else nv - 1
    u, v = torch.meshgrid(torch.arange(cu), torch.arange(cv), indexing="ij")
    u, v = u.reshape(-1), v.reshape(-1)
    u1, v1 = (u + 1) % nu, (v + 1) % nv
    a, b, c, d = u * nv + v, u1 * nv + v, u1 * nv + v1, u * nv + v1
    return torch.cat([torch.stack([a, b, c], 1), torch.stack([a, c, d], 1)])


def torus(n_major: int = 64, n_minor: int = 32, major: float = 1.0, minor: float = 0.3
          ) -> tuple[torch.Tensor, torch.Tensor]:
    """Torus of radii ``major > minor`` on an ``n_major x n_minor`` grid: 2·n_major·n_minor faces."""
    if not 0 < minor < major:
        raise InputError(f"torus needs 0 < minor < major, got minor={minor}, major={major}")
    if n_major < 3 or n_minor < 3:
        raise InputError("torus needs at least 3 samples in each direction")
    t = torch.arange(n_major, dtype=torch.float64) * (2 * math.pi / n_major)
    s = torch.arange(n_minor, dtype=torch.float64) * (2 * math.pi / n_minor)
    t, s = torch.meshgrid(t, s, indexing="ij")
    r = major + minor * torch.cos(s)
    v = torch.stack([r * torch.cos(t), r * torch.sin(t), minor * torch.sin(s)], -1).reshape(-1, 3)
    return v, _grid_faces(n_major, n_minor, True, True)


def _ring_faces(n_rings: int, m: int) -> torch.Tensor:
    """Faces of a closed surface made of a top pole (vertex 0), ``n_rings`` rings of ``m``
    vertices each (ring ``r`` vertex ``j`` at ``1 + r * m + j``, counter-clockwise seen from
    above) and a bottom pole (the last vertex), oriented outward."""
    j = torch.arange(m)
    top = torch.stack([torch.zeros_like(j), 1 + j, 1 + (j + 1) % m], 1)
    body = _grid_faces(n_rings, m, False, True) + 1
    south, last = 1 + n_rings * m, 1 + (n_rings - 1) * m
    bottom = torch.stack([torch.full_like(j, south), last + (j + 1) % m, last + j], 1)
    return torch.cat([top, body, bottom])


def uv_sphere(n_lat: int = 32, n_lon: int = 64, radius: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Latitude-longitude sphere with one vertex at each pole."""
    if n_lat < 2 or n_lon < 3:
        raise InputError("uv_sphere needs n_lat >= 2 and n_lon >= 3")
    theta = torch.arange(1, n_lat, dtype=torch.float64) * (math.pi / n_lat)
    phi = torch.arange(n_lon, dtype=torch.float64) * (2 * math.pi / n_lon)
    th, ph = torch.meshgrid(theta, phi, indexing="ij")
    ring = torch.stack([torch.sin(th) * torch.cos(ph), torch.sin(th) * torch.sin(ph), torch.cos(th)], -1)
    v = torch.cat([torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64), ring.reshape(-1, 3),
                   torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64)]) * radius
    return v, _ring_faces(n_lat - 1, n_lon)


def prism(polygon, height: float = 1.0, layers: int = 1, rings: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """Closed extrusion of a polygon star-shaped about the origin, from ``z = 0`` to ``height``.

    The side walls are ``layers`` rows of quads between copies of the polygon's vertices, each
    cap ``rings`` concentric copies of the polygon scaled by ``k / rings`` around a centre
    vertex (a fan of thin triangles when ``rings = 1``, as CAD exports have). Polygon vertices
    are kept, so its corners and the cap rims are sharp edges of the surface.

    Args:
        polygon: (m, 2) vertices, counter-clockwise, star-shaped about ``(0, 0)``; ``m >= 3``.
        height: extrusion length (> 0).
        layers, rings: subdivisions of the walls (along ``z``) and of each cap (radially).

    Returns:
        ``(verts, faces)``: ``m (layers + 2 rings - 1) + 2`` vertices, ``2 m (layers + 2 rings - 1)`` faces.
    """
    poly = torch.as_tensor(polygon, dtype=torch.float64)
    if poly.dim() != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
        raise InputError(f"prism polygon must have shape (m, 2) with m >= 3, got {tuple(poly.shape)}")
    if not height > 0 or layers < 1 or rings < 1:
        raise InputError(f"prism needs height > 0, layers >= 1, rings >= 1; got {height}, {layers}, {rings}")
    # cross product of consecutive vertices about the origin: > 0 everywhere iff star-shaped, CCW
    cross = poly[:, 0] * poly.roll(-1, 0)[:, 1] - poly[:, 1] * poly.roll(-1, 0)[:, 0]
    if not bool((cross > 0).all()):
        raise InputError("prism polygon must be counter-clockwise and star-shaped about the origin")
    k = torch.arange(1, rings, dtype=torch.float64) / rings
    z = torch.arange(layers, -1, -1, dtype=torch.float64) * (height / layers)
    scale = torch.cat([k, torch.ones(layers + 1, dtype=torch.float64), k.flip(0)])
    level = torch.cat([torch.full_like(k, height), z, torch.zeros_like(k)])
    ring = torch.cat([scale[:, None, None] * poly, level[:, None, None].expand(-1, poly.shape[0], 1)], -1)
    poles = torch.tensor([[0.0, 0.0, height], [0.0, 0.0, 0.0]], dtype=torch.float64)
    v = torch.cat([poles[:1], ring.reshape(-1, 3), poles[1:]])
    return v, _ring_faces(scale.shape[0], poly.shape[0])


def cylinder(n_around: int = 64, n_height: int = 16, rings: int = 8, radius: float = 1.0, height: float = 2.0
             ) -> tuple[torch.Tensor, torch.Tensor]:
    """Closed circular cylinder (a :func:`prism` over a regular ``n_around``-gon of ``radius``):
    sharp rims, flat caps; few ``n_height`` rows on a tall cylinder give long thin wall triangles."""
    if n_around < 3:
        raise InputError(f"cylinder needs n_around >= 3, got {n_around}")
    t = torch.arange(n_around, dtype=torch.float64) * (2 * math.pi / n_around)
    return prism(radius * torch.stack([torch.cos(t), torch.sin(t)], 1), height, n_height, rings)


def grid(nx: int = 16, ny: int = 16, size: float = 1.0, height=None, jitter: float = 0.0,
         seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Triangulated square ``[0, size]^2`` as a height field ``z = height(x, y)`` (flat if None).

    ``jitter`` moves interior vertices randomly by up to that fraction of the spacing, giving an
    irregular triangulation of the same domain (boundary kept straight).
    """
    if nx < 2 or ny < 2:
        raise InputError("grid needs at least 2 samples in each direction")
    x, y = torch.meshgrid(torch.linspace(0, size, nx, dtype=torch.float64),
                          torch.linspace(0, size, ny, dtype=torch.float64), indexing="ij")
    if jitter:
        g = torch.Generator().manual_seed(seed)
        interior = torch.zeros(nx, ny, dtype=torch.bool)
        interior[1:-1, 1:-1] = True
        h = size / (max(nx, ny) - 1)
        dx = (torch.rand(nx, ny, generator=g, dtype=torch.float64) - 0.5) * 2 * jitter * h
        dy = (torch.rand(nx, ny, generator=g, dtype=torch.float64) - 0.5) * 2 * jitter * h
        x, y = x + dx * interior, y + dy * interior
    z = torch.zeros_like(x) if height is None else height(x, y)
    v = torch.stack([x, y, z], -1).reshape(-1, 3)
    return v, _grid_faces(nx, ny, False, False)


def box(n: int = 8, size: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> tuple[torch.Tensor, torch.Tensor]:
    """Closed box centred at the origin, each side an ``n x n`` grid of squares cut in two
    triangles: ``12 n²`` faces, sharp 90° edges and corners (a minimal CAD-like test shape)."""
    if n < 1:
        raise InputError(f"box needs n >= 1, got {n}")
    if len(size) != 3 or not all(s > 0 for s in size):
        raise InputError(f"box size must be three positive lengths, got {size}")
    i, j = torch.meshgrid(torch.arange(n + 1), torch.arange(n + 1), indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
    cells = _grid_faces(n + 1, n + 1, False, False)
    points, faces = [], []
    for axis in range(3):
        for side in (0, n):
            p = torch.empty(i.shape[0], 3, dtype=torch.long)
            p[:, axis], p[:, (axis + 1) % 3], p[:, (axis + 2) % 3] = side, i, j
            f = cells if side == n else cells.flip(1)  # (axis+1, axis+2) grid is right-handed about +axis
            faces.append(f + sum(q.shape[0] for q in points))
            points.append(p)
    lattice, inverse = torch.unique(torch.cat(points), dim=0, return_inverse=True)
    scale = torch.tensor(size, dtype=torch.float64) / n
    return (lattice.double() - n / 2) * scale, inverse[torch.cat(faces)]
