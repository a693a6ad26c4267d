"""Image batches for osmosis: ``(B, C, H, W)`` float64, strictly positive after an offset.

Osmosis divides by the guidance image (drift ``∇v / v``) and by ``v_p + v_q`` on edges, so
every image it sees must be ``> 0``. Data in ``[0, 1]`` is shifted by ``offset`` before the
evolution (the authors' code uses 0.01 for shadow removal and 1 for compact data, spec §7.1)
and shifted back afterwards; the offset changes the drift ``∇v / (v + offset)`` and with it the
result, so it is a parameter, never implicit.

Reading and writing use Pillow (8-bit PNG/JPEG); written images are quantised exactly like the
authors' published outputs, ``round(255 * clip(u, 0, 1))``.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from torch import Tensor

from ..errors import InputError

#: MATLAB ``rgb2gray`` weights (spec §5.4)
GRAY_WEIGHTS = (0.298936021293775, 0.587043074451121, 0.114020904255103)


def check_images(x, name: str = "image", channels: int | None = None) -> Tensor:
    """Validate an image batch ``(B, C, H, W)`` (a ``(H, W)`` or ``(C, H, W)`` tensor gains the
    missing leading dims) and return it as float64 (a copy only if the dtype changes).

    Raises:
        InputError: not a real tensor, wrong rank, empty, non-finite values, or ``C != channels``.
    """
    if not isinstance(x, Tensor):
        raise InputError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.is_complex() or x.dtype == torch.bool:
        raise InputError(f"{name} must be real, got {x.dtype}")
    if x.dim() == 2:
        x = x[None, None]
    elif x.dim() == 3:
        x = x[None]
    if x.dim() != 4:
        raise InputError(f"{name} must be (B, C, H, W), got shape {tuple(x.shape)}")
    if x.numel() == 0:
        raise InputError(f"{name} is empty, shape {tuple(x.shape)}")
    if channels is not None and x.shape[1] != channels:
        raise InputError(f"{name} must have {channels} channel(s), got shape {tuple(x.shape)}")
    x = x.to(torch.float64)
    if not bool(torch.isfinite(x).all()):
        raise InputError(f"{name} has NaN or infinite values")
    return x


def check_mask(mask, like: Tensor, name: str = "mask") -> Tensor:
    """A per-image pixel mask ``(B, 1, H, W)`` bool matching the batch ``like`` ``(B, C, H, W)``;
    ``(H, W)`` and ``(1, 1, H, W)`` masks are broadcast over the batch."""
    if not isinstance(mask, Tensor):
        raise InputError(f"{name} must be a torch.Tensor, got {type(mask).__name__}")
    m = mask[None, None] if mask.dim() == 2 else mask
    B, _, H, W = like.shape
    if m.dim() != 4 or m.shape[1] != 1 or m.shape[2:] != (H, W) or m.shape[0] not in (1, B):
        raise InputError(f"{name} must be (B, 1, H, W) = ({B}, 1, {H}, {W}) or (H, W), "
                         f"got shape {tuple(mask.shape)}")
    if m.dtype != torch.bool:
        if m.is_floating_point() and not bool(((m == 0) | (m == 1)).all()):
            raise InputError(f"{name} must be binary (0/1 or bool)")
        m = m != 0
    return m.expand(B, 1, H, W).to(like.device)


def positive(x: Tensor, offset: float, name: str = "image") -> Tensor:
    """``x + offset`` ``(B, C, H, W)``, checked to be strictly positive (osmosis divides by it).

    Raises:
        InputError: an entry of ``x + offset`` is ``<= 0`` (named with its count and minimum).
    """
    y = check_images(x, name) + float(offset)
    bad = y <= 0
    if bool(bad.any()):
        raise InputError(f"{name} + offset {offset} must be > 0; {int(bad.sum())} entries are not "
                         f"(min {float(y.min()):.3g}); raise the offset")
    return y


def rgb_to_gray(x: Tensor) -> Tensor:
    """MATLAB ``rgb2gray``: ``(B, 3, H, W)`` -> ``(B, 1, H, W)``; grey batches pass unchanged."""
    x = check_images(x)
    if x.shape[1] == 1:
        return x
    if x.shape[1] != 3:
        raise InputError(f"rgb_to_gray needs 1 or 3 channels, got {x.shape[1]}")
    w = torch.tensor(GRAY_WEIGHTS, dtype=x.dtype, device=x.device)
    return (x * w[:, None, None]).sum(1, keepdim=True)


def quantize(x: Tensor) -> Tensor:
    """``round(255 * clip(x, 0, 1)) / 255``: the 8-bit value a written PNG holds, same shape."""
    return torch.round(255.0 * x.clamp(0.0, 1.0)) / 255.0


def read_image(path: str | os.PathLike, gray: bool = False) -> Tensor:
    """An image file as ``(1, C, H, W)`` float64 in ``[0, 1]`` (C = 1 or 3; alpha dropped).

    Args:
        gray: convert RGB to grey with the MATLAB weights.
    Raises:
        InputError: the file is missing or not an image Pillow can read.
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            mode = im.mode
            scale = 65535.0 if mode.startswith("I;16") else 255.0
            if mode in ("1", "LA"):
                im = im.convert("L")
            elif mode not in ("L", "RGB") and not mode.startswith("I;16"):  # RGBA, palette, CMYK, ...
                im = im.convert("RGB")
            a = np.asarray(im, dtype=np.float64) / scale
    except FileNotFoundError:
        raise InputError(f"{path}: no such image file") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{path}: cannot read image ({exc})") from None
    x = torch.from_numpy(a[None, None] if a.ndim == 2 else a.transpose(2, 0, 1)[None].copy())
    return rgb_to_gray(x) if gray else x


def read_mask(path: str | os.PathLike) -> Tensor:
    """A mask file as ``(1, 1, H, W)`` bool: ``False`` on black pixels, ``True`` on every other
    (MATLAB ``logical``; the authors' anti-aliased ``image`` mask needs exactly this rule)."""
    return read_image(path, gray=True) > 0


def to_uint8(x: Tensor) -> np.ndarray:
    """One image ``(C, H, W)`` or ``(1, C, H, W)`` in ``[0, 1]`` as an ``(H, W[, 3])`` uint8 array."""
    x = x.detach().reshape(-1, *x.shape[-2:]) if x.dim() == 4 else x.detach()
    a = torch.round(255.0 * x.clamp(0.0, 1.0)).to(torch.uint8).cpu().numpy()
    return a[0] if a.shape[0] == 1 else a.transpose(1, 2, 0)


def write_image(path: str | os.PathLike, x: Tensor) -> None:
    """Write one image ``(1, C, H, W)`` in ``[0, 1]`` as 8-bit (format from the suffix)."""
    from PIL import Image

    Image.fromarray(to_uint8(x)).save(path)


def side_by_side(tiles: list[Tensor], gap: int = 4) -> Tensor:
    """Images ``(1, C, H, W)`` (grey, colour or bool masks) of one height placed left to right
    on white, as one ``(1, 3, H, W_total)`` colour image."""
    rgb = [t.to(torch.float64).expand(1, 3, *t.shape[-2:]) for t in tiles]
    white = torch.ones(1, 3, rgb[0].shape[2], gap, dtype=torch.float64, device=rgb[0].device)
    parts = [p for t in rgb for p in (t, white)][:-1]
    return torch.cat(parts, dim=3)
