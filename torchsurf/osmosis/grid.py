"""The image grid as a graph for :class:`~torchsurf.osmosis.flux.EdgeFlux`, and the
pixel-centred central differences of the non-linear diffusivity.

Pixel ``(i, j)`` of an ``H x W`` image is node ``p = i W + j`` (row-major, as
``x.flatten(-2)``). Edges join 4-neighbours; no edge leaves the image, which is the discrete
no-flux (Neumann) boundary condition of osmosis (spec §4.3(e)).
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError

BOUNDARIES = ("rc_zero", "replicate")


def grid_edges(H: int, W: int, device=None) -> Tensor:
    """``(2, E)`` long edges of the ``H x W`` grid: first the vertical pairs
    ``(i, j)-(i+1, j)``, then the horizontal pairs ``(i, j)-(i, j+1)``; ``edges[0]`` is always
    the upper / left pixel. ``E = (H-1) W + H (W-1)``."""
    idx = torch.arange(H * W, device=device).reshape(H, W)
    p = torch.cat([idx[:-1, :].reshape(-1), idx[:, :-1].reshape(-1)])
    q = torch.cat([idx[1:, :].reshape(-1), idx[:, 1:].reshape(-1)])
    return torch.stack([p, q])


def central_gradient(x: Tensor, boundary: str = "rc_zero", h: float = 1.0) -> Tensor:
    """Central differences ``(B, C, 2, H, W)`` of ``x (B, C, H, W)``: ``[:, :, 0]`` along the
    width, ``(x[..., j+1] - x[..., j-1]) / 2h``, ``[:, :, 1]`` along the height.

    Computed by ``kornia.filters.spatial_gradient(mode='diff', normalized=True)`` (replicate
    padding: one-sided half differences at the border, ``boundary="replicate"``). The authors'
    code instead sets the width derivative to 0 on the first and last column and the height
    derivative on the first and last row (``boundary="rc_zero"``, spec §4.3(a)).
    """
    from kornia.filters import spatial_gradient

    if boundary not in BOUNDARIES:
        raise InputError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
    grad = spatial_gradient(x, mode="diff", order=1, normalized=True) / h
    if boundary == "rc_zero":
        grad[:, :, 0, :, 0] = 0.0
        grad[:, :, 0, :, -1] = 0.0
        grad[:, :, 1, 0, :] = 0.0
        grad[:, :, 1, -1, :] = 0.0
    return grad
