"""Image quality metrics as MATLAB computes them (spec §5.5): SSIM, MSE (``immse``), PSNR.

:func:`ssim` follows MATLAB R2021a ``ssim(A, ref)`` with its defaults: a normalised Gaussian
window of standard deviation 1.5 and 11 taps, replicate padding, ``K1 = 0.01``, ``K2 = 0.03``,
dynamic range ``L = 1`` and unit exponents, i.e. the map

    ((2 mu_x mu_y + C1) (2 sigma_xy + C2)) / ((mu_x² + mu_y² + C1) (sigma_x² + sigma_y² + C2))

averaged over every pixel. A colour image is one 3-D volume to MATLAB: the Gaussian also runs
along the channel axis (replicate-padded) and the map is averaged over the volume; that, not a
per-channel mean, reproduces the thesis's numbers. (``kornia.metrics.ssim`` is 2-D per
channel with reflect padding, so it does not.)
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from ..errors import InputError
from .images import check_images

SIGMA = 1.5
K1, K2 = 0.01, 0.03


def gaussian_window(sigma: float = SIGMA, dtype=torch.float64, device=None) -> Tensor:
    """Normalised 1-D Gaussian ``(2 ceil(3 sigma) + 1,)`` (11 taps for sigma 1.5)."""
    r = math.ceil(3 * sigma)
    x = torch.arange(-r, r + 1, dtype=dtype, device=device)
    w = torch.exp(-x.square() / (2 * sigma ** 2))
    return w / w.sum()


def _filter_axis(x: Tensor, w: Tensor, dim: int) -> Tensor:
    """Correlate ``x`` with ``w`` along ``dim``, replicate padding (output of ``x``'s shape)."""
    moved = x.movedim(dim, -1)
    shape = moved.shape
    r = (w.numel() - 1) // 2
    line = F.pad(moved.reshape(-1, 1, shape[-1]), (r, r), mode="replicate")
    return F.conv1d(line, w.view(1, 1, -1)).reshape(shape).movedim(-1, dim)


def _gaussian_filter(x: Tensor, dims: tuple[int, ...], w: Tensor) -> Tensor:
    for d in dims:
        x = _filter_axis(x, w, d)
    return x


def ssim_map(x: Tensor, ref: Tensor, volumetric: bool = True, data_range: float = 1.0) -> Tensor:
    """The SSIM map ``(B, C, H, W)`` of ``x`` against ``ref`` (both ``(B, C, H, W)``).

    Args:
        volumetric: filter colour images along the channel axis too (MATLAB, default); ``False``
            filters each channel in 2-D.
        data_range: ``L`` (1 for data in ``[0, 1]``).
    """
    x, ref = check_images(x, "x"), check_images(ref, "ref")
    if x.shape != ref.shape:
        raise InputError(f"ssim: x {tuple(x.shape)} and ref {tuple(ref.shape)} must have one shape")
    w = gaussian_window(dtype=x.dtype, device=x.device)
    dims = (1, 2, 3) if volumetric and x.shape[1] > 1 else (2, 3)
    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    mu_x, mu_y = _gaussian_filter(x, dims, w), _gaussian_filter(ref, dims, w)
    sxx = _gaussian_filter(x * x, dims, w) - mu_x * mu_x
    syy = _gaussian_filter(ref * ref, dims, w) - mu_y * mu_y
    sxy = _gaussian_filter(x * ref, dims, w) - mu_x * mu_y
    return ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x * mu_x + mu_y * mu_y + c1) * (sxx + syy + c2))


def ssim(x: Tensor, ref: Tensor, volumetric: bool = True, data_range: float = 1.0) -> Tensor:
    """MATLAB ``ssim(x, ref)`` per image ``(B,)`` (module doc); arguments as :func:`ssim_map`."""
    return ssim_map(x, ref, volumetric, data_range).mean((1, 2, 3))


def mse(x: Tensor, ref: Tensor) -> Tensor:
    """MATLAB ``immse``: mean squared difference per image ``(B,)`` of ``(B, C, H, W)`` batches."""
    x, ref = check_images(x, "x"), check_images(ref, "ref")
    if x.shape != ref.shape:
        raise InputError(f"mse: x {tuple(x.shape)} and ref {tuple(ref.shape)} must have one shape")
    return (x - ref).square().mean((1, 2, 3))


def psnr(x: Tensor, ref: Tensor, data_range: float = 1.0) -> Tensor:
    """``10 log10(L² / MSE)`` per image ``(B,)`` (inf for identical images)."""
    return 10.0 * torch.log10(data_range ** 2 / mse(x, ref))
