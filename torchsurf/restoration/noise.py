"""Synthetic degradation of ch. 2 (thesis eq. 2.29): Gaussian noise along a direction,
and the estimate of its level from a noisy mesh alone.

``V0 = V_GT + eta * d`` with ``eta_i ~ N(0, sigma_b^2)`` i.i.d. per vertex, ``sigma_b = gamma_b *
mean edge length`` of the clean mesh ``b`` of the batch, and ``d_i`` a unit direction: the
area-weighted vertex normal (``"normal"``, the default) or a uniformly random direction
(``"random"``). This is the Gaussian noise tool of ``bldeng/GuidedDenoising``.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..loop import item_median
from ..ops.geometry import mean_edge_length, per_mesh_mean, vertex_normals
from ..structures.meshes import Meshes, check_meshes
from .baselines import Umbrella, taubin_smoothing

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


def add_noise(meshes: Meshes, gamma, direction: str = "normal", generator: torch.Generator | None = None,
              fraction: float = 1.0) -> torch.Tensor:
    """Noisy packed vertices ``V_GT + eta * d`` (eq. 2.29) for every mesh of the batch at once.

    Args:
        meshes: the clean batch; its vertices are not modified.
        gamma: noise level (``sigma = gamma * mean edge length`` per mesh), a float or (B,) values.
        direction: ``"normal"`` (area-weighted unit vertex normal of the clean mesh) or
            ``"random"`` (uniform on the sphere, drawn after ``eta``).
        generator: optional ``torch.Generator`` on the meshes' device, for reproducible draws.
        fraction: share of the vertices that move, drawn uniformly (after the directions);
            below 1 this is impulsive noise (the shared Twelve0.5Impulsive pair moves half).

    Returns:
        (V, 3) noisy vertices, same dtype and device as ``meshes.verts_packed()``; no autograd
        link to the input. Isolated vertices have a zero normal and so stay put with ``"normal"``.
    """
    check_meshes(meshes, "add_noise")
    if direction not in DIRECTIONS:
        raise InputError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    if not 0 < fraction <= 1:
        raise InputError(f"fraction must lie in (0, 1], got {fraction!r}")
    sigma = noise_sigma(meshes, gamma)
    verts = meshes.verts_packed().detach()
    eta = torch.randn(verts.shape[0], dtype=verts.dtype, device=verts.device, generator=generator)
    eta = eta * sigma[meshes.vertex_batch]
    if direction == "normal":
        d = vertex_normals(verts, meshes.faces_packed(), "area")
    else:
        d = random_directions(verts.shape[0], verts.dtype, verts.device, generator)
    if fraction < 1:
        eta = eta * (torch.rand(verts.shape[0], dtype=verts.dtype, device=verts.device, generator=generator) < fraction)
    return verts + eta[:, None] * d


#: Normal MAD to standard deviation: the MAD of N(0, 1) is 1 / 1.4826.
MAD_TO_SIGMA = 1.4826
#: Taubin pairs of the smoothed copy behind the estimate (and the denoiser's safeguard).
NOISE_SMOOTHING = 10


@torch.no_grad()
def estimate_noise_level(meshes: Meshes, smoothing_iterations: int = NOISE_SMOOTHING) -> torch.Tensor:
    """(B,) noise level ``gamma = sigma / mean edge length`` of each noisy mesh, from itself alone.

    The umbrella residual ``r_i = v_i - mean_{j ~ i} v_j`` of a vertex displaced by ``eta_i``
    along the normal has normal component ``eta_i - mean_j eta_j`` plus a smooth curvature
    term: its spread is ``sigma sqrt(1 + 1/deg)`` about a slowly varying centre. Normals and the
    edge-length unit come from a Taubin-smoothed copy (:func:`taubin_smoothing`, which the
    noise barely tilts), and the spread is robust: ``1.4826 MAD`` about the median over the
    interior vertices of each mesh, so features and impulsive outliers do not inflate it. For
    impulsive noise it reads the noise of the typical vertex (about 0.5 gamma when half move).

    Random-direction noise is read through its normal component (about ``gamma / sqrt 3``),
    which is the part that tilts face normals. A clean mesh reads near 0 (its tessellation's
    own residual spread: under 0.05 on boxes, spheres, tori and cylinders).

    Args:
        meshes: the noisy batch (not modified).
        smoothing_iterations: Taubin pairs of the smoothed copy (>= 1).

    Returns:
        (B,) float, the meshes' dtype (a mesh without interior vertices is read from its
        boundary vertices).
    """
    check_meshes(meshes, "estimate_noise_level")
    if isinstance(smoothing_iterations, bool) or not isinstance(smoothing_iterations, int) or smoothing_iterations < 1:
        raise InputError(f"smoothing_iterations must be an integer >= 1, got {smoothing_iterations!r}")
    return noise_level_from(meshes, taubin_smoothing(meshes, smoothing_iterations))


@torch.no_grad()
def noise_level_from(meshes: Meshes, smooth: torch.Tensor) -> torch.Tensor:
    """(B,) :func:`estimate_noise_level` with the smoothed vertices ``smooth`` (V, 3) given."""
    verts, topo, n = meshes.verts_packed().detach(), meshes.topology, len(meshes)
    origin, target = topo.edges.reshape(-1), topo.edges.flip(1).reshape(-1)
    degree = torch.bincount(origin, minlength=verts.shape[0]).to(verts.dtype)
    # the uniform umbrella is mean_j v_j - v_i: the residual with its sign flipped
    residual = -Umbrella(origin, target, torch.ones_like(origin, dtype=verts.dtype), verts.shape[0])(verts)
    along = (residual * vertex_normals(smooth, meshes.faces_packed(), "area")).sum(1)
    used = (degree > 0) & ~topo.is_boundary_vertex
    none = torch.bincount(meshes.vertex_batch[used], minlength=n) == 0
    used = used | none[meshes.vertex_batch]  # a mesh of boundary vertices only is read from them all
    batch = meshes.vertex_batch[used]
    d = along[used]
    centre = item_median(d, batch, n)
    spread = MAD_TO_SIGMA * item_median((d - centre[batch]).abs(), batch, n)
    mean_degree = per_mesh_mean(degree[used], batch, n)
    sigma = spread / torch.sqrt(1 + 1 / mean_degree.clamp(min=1))
    unit = mean_edge_length(smooth, topo, meshes.edge_batch, n)
    return torch.nan_to_num(sigma / unit, nan=0.0)
