"""Compact data representation by osmosis (thesis §5.4 (5.5), §6.3.3).

Only the drift on an edge set ``Omega_b`` is stored; the image is reconstructed from a
constant ``u0 = mean(v)`` by osmosis with the canonical drift kept on the edges and 0 elsewhere
(the non-linear model is TV flow off the edges). Colour images are converted to grey first
(MATLAB weights), as in the authors' code.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .evolve import OsmosisResult, evolve
from .images import check_images, check_mask, rgb_to_gray
from .masks import thicken
from .params import OsmosisParams, load_params


def canny_edges(v: Tensor, sigma: float = math.sqrt(2.0), high_quantile: float = 0.7,
                low_ratio: float = 0.4) -> Tensor:
    """Canny edge mask ``(B, 1, H, W)`` bool of grey images ``v (B, 1, H, W)`` in ``[0, 1]``.

    ``kornia.filters.canny`` with MATLAB-like automatic hysteresis thresholds: ``high`` is the
    ``high_quantile`` of the gradient magnitude (MATLAB: 70 % of the pixels are not edges),
    ``low = low_ratio * high``. It is not MATLAB's detector, so masks differ from the authors'
    (spec §6.2); pass their mask to reproduce their numbers.
    """
    from kornia.filters import canny

    v = check_images(v, "v", channels=1)
    size = 2 * math.ceil(3 * sigma) + 1
    kw = {"kernel_size": (size, size), "sigma": (sigma, sigma)}
    out = torch.zeros_like(v, dtype=torch.bool)
    for b in range(v.shape[0]):  # one pair of thresholds per image
        magnitude, _ = canny(v[b:b + 1], low_threshold=0.1, high_threshold=0.2, **kw)
        high = float(torch.quantile(magnitude.flatten().float(), high_quantile))
        high = max(high, 1e-12)
        _, edges = canny(v[b:b + 1], low_threshold=low_ratio * high, high_threshold=high, **kw)
        out[b] = edges[0] > 0
    return out


def compact_representation(v: Tensor, edges: Tensor | None = None, params: OsmosisParams | str | None = None,
                           progress: bool = True) -> OsmosisResult:
    """Reconstruct images ``v (B, C, H, W)`` in ``[0, 1]`` from their drift on an edge set.

    Args:
        edges: ``(B, 1, H, W)`` or ``(H, W)`` bool edge set ``Omega_b`` (``True`` = edge), or
            ``None`` for :func:`canny_edges`; grown by ``params.thickening`` pixels.
        params: :class:`OsmosisParams` or a preset name (default ``"compact"``).

    Returns:
        :class:`~torchsurf.osmosis.evolve.OsmosisResult` with the grey reconstruction
        ``(B, 1, H, W)``; compare it with ``rgb_to_gray(v)``.
    """
    params = load_params("compact" if params is None else params)
    v = rgb_to_gray(check_images(v, "v"))
    if edges is None:
        edges = canny_edges(v, params.canny_sigma, params.canny_high_quantile, params.canny_low_ratio)
    edges = thicken(check_mask(edges, v, "edges"), params.thickening)
    u0 = (v + params.offset).mean((1, 2, 3), keepdim=True).expand_as(v) - params.offset
    return evolve(u0, v, edges, params, progress=progress)
