"""Morphological thickening of binary masks, as the authors' data was made (spec §5.6)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from ..errors import InputError


def thicken(mask: Tensor, n: int) -> Tensor:
    """Grow the ``True`` set of ``mask (B, 1, H, W)`` bool by ``n`` pixels, shrink it for ``n < 0``.

    MATLAB ``imdilate`` / ``imerode`` with the square element ``ones(|n| + 1)``, origin
    ``floor((k + 1) / 2)`` for ``k = |n| + 1`` (off centre when ``k`` is even); outside the image
    counts as ``False`` for growing and ``True`` for shrinking. On the authors' shadow masks this
    reproduces their published ``*_size_N.png`` files.
    """
    if isinstance(n, bool) or not isinstance(n, int):
        raise InputError(f"thickening must be an int, got {n!r}")
    if n == 0:
        return mask
    k = abs(n) + 1
    c = (k + 1) // 2  # 1-based origin of MATLAB's structuring element
    if n > 0:  # dilation reflects the element: offsets -(k-c) .. c-1
        pad, x, fill = (k - c, c - 1), mask, 0.0
    else:  # erosion = complement of the dilation of the complement, offsets -(c-1) .. k-c
        pad, x, fill = (c - 1, k - c), ~mask, 0.0
    padded = F.pad(x.to(torch.float32), (pad[0], pad[1], pad[0], pad[1]), value=fill)
    grown = F.max_pool2d(padded, k, stride=1) > 0.5
    return grown if n > 0 else ~grown
