"""Non-linear osmosis of thesis ch. 6: ``du/dt = div(g(|s|) (∇u - d u))``, ``s = ∇u - d u``.

The diffusivity ``g`` is computed at pixel centres from central differences (spec §4.3(a)):
``s = central_gradient(u) - pixel_drift(v) * u`` (the drift term only on drift-active pixels),
then averaged onto the grid edges, ``c_pq = (g_p + g_q) / (2 h²)``; the drift on the edges is
the linear model's. Two diffusivity forms:

* ``"rc"`` (the authors' code, which produced the thesis numbers): ``g = 1 / (|s|^p + eps)``;
* ``"thesis"`` (the text): ``g = (|s|² + eps)^(-p/2)``.

``p`` in ``[1, 2)``; ``p = 1`` is the TV flow of ``u / v`` (Prop. 6.1.2).
"""

from __future__ import annotations

from torch import Tensor

from ..errors import InputError
from .drift import pixel_drift
from .grid import central_gradient
from .linear import LinearOsmosis

G_FORMS = ("rc", "thesis")


def diffusivity(s_norm: Tensor, eps: float, p: float = 1.0, form: str = "rc") -> Tensor:
    """``g(|s|)`` of the ``form`` (module doc), elementwise on ``s_norm >= 0`` (any shape)."""
    if form == "rc":
        return 1.0 / (s_norm ** p + eps)
    if form == "thesis":
        return (s_norm ** 2 + eps) ** (-p / 2.0)
    raise InputError(f"g_form must be one of {G_FORMS}, got {form!r}")


class NonlinearOsmosis(LinearOsmosis):
    """Non-linear osmosis model (thesis (6.1), (6.12), (6.20)) of a batch of guidance images.

    Args:
        v, active, edge_rule, h: as :class:`LinearOsmosis`.
        eps: regularisation of ``g`` (> 0; the authors use 1e-7 for removal).
        p: exponent, ``1 <= p < 2``.
        g_form: ``"rc"`` or ``"thesis"`` (module doc).
        boundary: central differences at the image border, ``"rc_zero"`` or ``"replicate"``
            (:func:`~torchsurf.osmosis.grid.central_gradient`).
    """

    constant = False

    def __init__(self, v: Tensor, active: Tensor | None = None, edge_rule: str = "first", h: float = 1.0,
                 eps: float = 1e-7, p: float = 1.0, g_form: str = "rc", boundary: str = "rc_zero"):
        super().__init__(v, active, edge_rule, h)
        if not eps > 0:
            raise InputError(f"eps must be > 0, got {eps}")
        if not 1.0 <= p < 2.0:
            raise InputError(f"p must lie in [1, 2), got {p}")
        if g_form not in G_FORMS:
            raise InputError(f"g_form must be one of {G_FORMS}, got {g_form!r}")
        self.eps, self.p, self.g_form, self.boundary = float(eps), float(p), g_form, boundary
        self.drift = pixel_drift(self.v, self.active, boundary, self.h)

    def pixel_diffusivity(self, u: Tensor) -> Tensor:
        """``g`` at the pixel centres ``(B, C, H, W)`` for the state ``u (B, C, H, W)``."""
        s = central_gradient(u, self.boundary, self.h) - self.drift * u[:, :, None]
        return diffusivity(s.square().sum(2).sqrt(), self.eps, self.p, self.g_form)

    def conductance(self, u: Tensor) -> Tensor:
        """Edge conductance ``(g_p + g_q) / (2 h²)`` ``(B, C, E)``."""
        g = self.pixel_diffusivity(u).flatten(-2)
        p, q = self.flux.edges
        return (g[..., p] + g[..., q]) / (2.0 * self.h ** 2)
