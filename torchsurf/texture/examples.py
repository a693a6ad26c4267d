"""Procedural stand-ins for the thesis' examples (spec §8, reproduction plan [D]).

Parametric bases ``X(t, s)`` (cylinder, sphere, torus) with patches given as ``(t, s)``
rectangles on their grid lines, the displacement-mapping ground truth (thesis (1.47),
``X_T = X_I + N_I h``) of a texture laid linearly over such a rectangle, a free-form closed
surface and a few height-field textures. All lengths in units of the unit sphere / cylinder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..structures.meshes import Meshes
from ..structures.primitives import _grid_faces, icosphere
from .textures import Texture, height_field_texture


@dataclass(frozen=True)
class ParametricSurface:
    """A surface ``X(t, s)`` sampled on a grid, right-handed: ``X_t x X_s`` is the outward normal.

    Attributes:
        kind: ``"cylinder"``, ``"sphere"`` or ``"torus"``.
        t, s: (n_t,), (n_s,) the grid's parameter values (``t`` periodic for all three, ``s``
            for the torus only).
        mesh: the sampled base ``M_I``, vertex ``i * n_s + j`` at ``X(t_i, s_j)`` (the sphere
            adds its two poles last).
    """

    kind: str
    t: torch.Tensor
    s: torch.Tensor
    mesh: Meshes

    def point(self, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """(..., 3) ``X(t, s)``."""
        return surface_point(self.kind, t, s)

    def normal(self, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """(..., 3) unit outward normal at ``(t, s)``."""
        eps = 1e-6
        xt = self.point(t + eps, s) - self.point(t - eps, s)
        xs = self.point(t, s + eps) - self.point(t, s - eps)
        n = torch.linalg.cross(xt, xs, dim=-1)
        return n / n.norm(dim=-1, keepdim=True)

    def patch_mask(self, t_range: tuple[float, float], s_range: tuple[float, float]) -> torch.Tensor:
        """(V,) bool vertex mask of the grid vertices with ``t`` (mod 2 pi, in ``[-pi, pi)``) and
        ``s`` inside the closed ranges (``1e-9`` slack so grid lines on the edges count)."""
        t = torch.remainder(self.t + math.pi, 2 * math.pi) - math.pi
        in_t = (t >= t_range[0] - 1e-9) & (t <= t_range[1] + 1e-9)
        in_s = (self.s >= s_range[0] - 1e-9) & (self.s <= s_range[1] + 1e-9)
        mask = (in_t[:, None] & in_s[None, :]).reshape(-1)
        extra = self.mesh.verts_packed().shape[0] - mask.numel()
        return torch.cat([mask, mask.new_zeros(extra)])

    def displacement_mapping(self, texture: Texture, t_range, s_range) -> torch.Tensor:
        """(n_S, 3) thesis (1.47) for a grid texture laid over the rectangle: texture column
        ``c`` of ``W`` at ``t = t0 + c / (W - 1) (t1 - t0)``, row ``r`` at ``s`` likewise, displaced
        along the exact normal by the texture's height above its boundary mean."""
        if texture.grid_shape is None:
            raise InputError("displacement_mapping needs a grid (image / height-field) texture")
        rows, cols = texture.grid_shape
        r, c = torch.meshgrid(torch.arange(rows, dtype=torch.float64), torch.arange(cols, dtype=torch.float64),
                              indexing="ij")
        t = (t_range[0] + c / (cols - 1) * (t_range[1] - t_range[0])).reshape(-1)
        s = (s_range[0] + r / (rows - 1) * (s_range[1] - s_range[0])).reshape(-1)
        h = texture.displacement[:, 2] - texture.displacement[texture.loop, 2].mean()
        return self.point(t, s) + h[:, None] * self.normal(t, s)


def surface_point(kind: str, t: torch.Tensor, s: torch.Tensor, major: float = 1.0, minor: float = 0.4
                  ) -> torch.Tensor:
    """(..., 3) the unit cylinder ``(cos t, sin t, s)``, the unit sphere at longitude ``t`` and
    latitude ``s``, or the torus of radii ``major``, ``minor``."""
    if kind == "cylinder":
        return torch.stack([torch.cos(t), torch.sin(t), s], -1)
    if kind == "sphere":
        return torch.stack([torch.cos(s) * torch.cos(t), torch.cos(s) * torch.sin(t), torch.sin(s)], -1)
    if kind == "torus":
        r = major + minor * torch.cos(s)
        return torch.stack([r * torch.cos(t), r * torch.sin(t), minor * torch.sin(s)], -1)
    raise InputError(f"surface kind must be 'cylinder', 'sphere' or 'torus', got {kind!r}")


def parametric_surface(kind: str, n_t: int = 64, n_s: int = 33) -> ParametricSurface:
    """Sample a cylinder (``s`` in ``[-pi/2, pi/2]``, open ends), sphere (latitudes strictly
    between the poles, plus the poles) or torus (both periodic) on an ``n_t x n_s`` grid."""
    t = torch.arange(n_t, dtype=torch.float64) * (2 * math.pi / n_t)
    if kind == "torus":
        s = torch.arange(n_s, dtype=torch.float64) * (2 * math.pi / n_s) - math.pi
    elif kind == "sphere":
        s = torch.linspace(-math.pi / 2, math.pi / 2, n_s + 2, dtype=torch.float64)[1:-1]
    else:
        s = torch.linspace(-math.pi / 2, math.pi / 2, n_s, dtype=torch.float64)
    tt, ss = torch.meshgrid(t, s, indexing="ij")
    verts = surface_point(kind, tt, ss).reshape(-1, 3)
    faces = _grid_faces(n_t, n_s, True, kind == "torus")
    if kind == "sphere":  # close the latitude strip with a fan at each pole
        i = torch.arange(n_t)
        south, north = n_t * n_s, n_t * n_s + 1
        caps = torch.cat([torch.stack([torch.full_like(i, south), ((i + 1) % n_t) * n_s, i * n_s], 1),
                          torch.stack([torch.full_like(i, north), i * n_s + n_s - 1, ((i + 1) % n_t) * n_s + n_s - 1],
                                      1)])
        verts = torch.cat([verts, torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]], dtype=torch.float64)])
        faces = torch.cat([faces, caps])
    return ParametricSurface(kind, t, s, Meshes(verts, faces))


def free_form(level: int = 4) -> Meshes:
    """A smooth closed free-form surface: an icosphere whose radius varies by
    ``1 + 0.25 sin(3x) cos(2y) + 0.15 z^2`` (several curvature signs and scales)."""
    v, f = icosphere(level)
    r = 1 + 0.25 * torch.sin(3 * v[:, 0]) * torch.cos(2 * v[:, 1]) + 0.15 * v[:, 2] ** 2
    return Meshes(v * r[:, None], f)


def cap_mask(mesh: Meshes, direction, cos_angle: float) -> torch.Tensor:
    """(V,) bool: vertices whose direction from the origin is within ``acos(cos_angle)`` of ``direction``."""
    v = mesh.verts_packed()
    d = torch.as_tensor(direction, dtype=v.dtype)
    return (v / v.norm(dim=1, keepdim=True)) @ (d / d.norm()) > cos_angle


def egg_crate(n: int, bumps: int = 3, height: float = 0.05) -> Texture:
    """``n x n`` texture of ``bumps x bumps`` smooth bumps, zero on the border; the peak height is
    ``height`` times the texture's side length (so it survives the rescaling to ``|b_P|``)."""
    u = torch.arange(n, dtype=torch.float64) / (n - 1)
    g = (1 - torch.cos(2 * math.pi * bumps * u)) / 2
    return height_field_texture(g[:, None] * g[None, :], amplitude=height * (n - 1))
