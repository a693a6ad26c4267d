"""Synthetic degradation of ch. 2 (spec §4.1, thesis eq. 2.29): Gaussian noise along a direction.

``V0 = V_GT + eta * d`` with ``eta_i ~ N(0, sigma_b^2)`` i.i.d. per vertex, ``sigma_b = gamma_b *
mean edge length`` of the clean mesh ``b`` of the batch, and ``d_i`` a unit direction: the
area-weighted vertex normal (``"normal"``, the default) or a uniformly random direction
(``"random"``). This is the Gaussian noise tool of ``bldeng/GuidedDenoising``.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..ops.geometry import mean_edge_length, vertex_normals
from ..structures.meshes import Meshes, check_meshes

DIRECTIONS = ("normal", "random")


def _per_mesh_gamma(gamma, meshes: Meshes) -> torch.Tensor:
    """(B,) noise levels from a scalar or one value per mesh; rejects negative or non-finite."""
    g = torch.as_tensor(gamma, dtype=meshes.dtype).reshape(-1).to(meshes.device)
    if g.numel() not in (1, len(meshes)):
        raise InputError(f"gamma must be one value or one per mesh ({len(meshes)}), got {g.numel()} values")
    if not bool(torch.isfinite(g).all()) or bool((g < 0).any()):
        raise InputError(f"gamma must be finite and >= 0, got {g.tolist()}")
    return g.expand(len(meshes))


def noise_sigma(meshes: Meshes, gamma) -> torch.Tensor:
    """(B,) noise standard deviation ``gamma * mean edge length`` of each (clean) mesh.

    Args:
        gamma: noise level, a float or a (B,) sequence/tensor (one per mesh).
    """
    check_meshes(meshes, "noise_sigma")
    g = _per_mesh_gamma(gamma, meshes)
    verts = meshes.verts_packed().detach()
    return g * mean_edge_length(verts, meshes.topology, meshes.edge_batch, len(meshes))


def random_directions(n: int, dtype=torch.float64, device=None, generator: torch.Generator | None = None
                      ) -> torch.Tensor:
    """(n, 3) directions uniform on the unit sphere (normalised isotropic Gaussians)."""
    d = torch.randn(n, 3, dtype=dtype, device=device, generator=generator)
    length = d.norm(dim=1, keepdim=True)
    # a zero draw has probability 0; map it to +z rather than NaN
    fallback = torch.tensor([0.0, 0.0, 1.0], dtype=dtype, device=device).expand(n, 3)
    return torch.where(length > 0, d / length.clamp(min=torch.finfo(dtype).tiny), fallback)


def add_noise(meshes: Meshes, gamma, direction: str = "normal", generator: torch.Generator | None = None
              ) -> torch.Tensor:
    """Noisy packed vertices ``V_GT + eta * d`` (spec §4.1) for every mesh of the batch at once.

    Args:
        meshes: the clean batch; its vertices are not modified.
        gamma: noise level (``sigma = gamma * mean edge length`` per mesh), a float or (B,) values.
        direction: ``"normal"`` (area-weighted unit vertex normal of the clean mesh) or
            ``"random"`` (uniform on the sphere, drawn after ``eta``).
        generator: optional ``torch.Generator`` on the meshes' device, for reproducible draws.

    Returns:
        (V, 3) noisy vertices, same dtype and device as ``meshes.verts_packed()``; no autograd
        link to the input. Isolated vertices have a zero normal and so stay put with ``"normal"``.
    """
    check_meshes(meshes, "add_noise")
    if direction not in DIRECTIONS:
        raise InputError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    sigma = noise_sigma(meshes, gamma)
    verts = meshes.verts_packed().detach()
    eta = torch.randn(verts.shape[0], dtype=verts.dtype, device=verts.device, generator=generator)
    eta = eta * sigma[meshes.vertex_batch]
    if direction == "normal":
        d = vertex_normals(verts, meshes.faces_packed(), "area")
    else:
        d = random_directions(verts.shape[0], verts.dtype, verts.device, generator)
    return verts + eta[:, None] * d
