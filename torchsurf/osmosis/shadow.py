"""Shadow and spot-light removal by osmosis (thesis §5.4, §6.3.1-6.3.2).

``u0 = v = f``; the drift is canonical off a band ``Omega_b`` around the shadow (or light)
border and 0 on it, so only the band balances the intensities of the differently lit regions
(linear model: Laplace diffusion there, which over-smooths; non-linear model: TV flow).
"""

from __future__ import annotations

from torch import Tensor

from .evolve import OsmosisResult, evolve
from .images import check_images, check_mask
from .masks import thicken
from .params import OsmosisParams, load_params


def remove_shadow(f: Tensor, band: Tensor, params: OsmosisParams | str | None = None,
                  reference: Tensor | None = None, progress: bool = True) -> OsmosisResult:
    """Remove a shadow (or a spot light) from images ``f (B, C, H, W)`` in ``[0, 1]``.

    Args:
        band: ``(B, 1, H, W)`` or ``(H, W)`` bool, ``True`` on the band ``Omega_b`` around the
            border of the shadow (in the authors' mask files the band is black: pass
            ``~read_mask(path)``); grown by ``params.thickening`` pixels first.
        params: :class:`OsmosisParams` or a preset name (default ``"shadow"``).
        reference: ground truth ``(B, C, H, W)``, needed by ``stop="mse"``.

    Returns:
        :class:`~torchsurf.osmosis.evolve.OsmosisResult`; ``result.image`` is the corrected batch.
    """
    params = load_params(params)
    f = check_images(f, "f")
    band = thicken(check_mask(band, f, "band"), params.thickening)
    return evolve(f, f, ~band, params, reference, progress)


def remove_spotlight(f: Tensor, band: Tensor, params: OsmosisParams | str | None = None,
                     reference: Tensor | None = None, progress: bool = True) -> OsmosisResult:
    """Remove a spot light: the model, masks and arguments of :func:`remove_shadow` (thesis (6.27))."""
    return remove_shadow(f, band, params, reference, progress)
