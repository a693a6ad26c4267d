"""Linear osmosis ``du/dt = Δu - div(d u)`` on an image grid (Weickert et al. 2013, discretised
as Vogel et al. 2013; spec §1, §4.3 with ``g = 1``).

The spatial operator is :class:`~torchsurf.osmosis.flux.EdgeFlux` on the 4-neighbour grid with
conductance ``1 / h²`` and the canonical drift of ``v`` on the edges kept by the mask, 0 on the
others: with the drift canonical everywhere the steady state is ``(mean(u0) / mean(v)) v``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError
from .drift import EDGE_RULES, canonical_theta, edge_drift_mask
from .flux import EdgeFlux
from .grid import grid_edges
from .images import check_images, check_mask


class LinearOsmosis:
    """Linear osmosis model of a batch of guidance images.

    Args:
        v: ``(B, C, H, W)`` guidance images, ``> 0`` (offset already added).
        active: ``(B, 1, H, W)`` bool drift-active pixels (shared by the channels), or ``None``
            (the drift is canonical everywhere).
        edge_rule: which grid edges keep their drift, see
            :func:`~torchsurf.osmosis.drift.edge_drift_mask`.
        h: grid spacing.

    Attributes:
        flux: the :class:`EdgeFlux` of the ``H x W`` grid.
        theta: ``(B, C, E)`` edge drift (0 on masked edges).
    """

    #: the conductance does not depend on u: one matrix for the whole evolution
    constant = True

    def __init__(self, v: Tensor, active: Tensor | None = None, edge_rule: str = "first", h: float = 1.0):
        v = check_images(v, "v")
        if bool((v <= 0).any()):
            raise InputError(f"guidance image v must be > 0 (min {float(v.min()):.3g}); add an offset")
        if not h > 0:
            raise InputError(f"grid spacing h must be > 0, got {h}")
        if edge_rule not in EDGE_RULES:
            raise InputError(f"edge_rule must be one of {EDGE_RULES}, got {edge_rule!r}")
        B, C, H, W = v.shape
        self.v, self.h, self.shape = v, float(h), (B, C, H, W)
        self.active = None if active is None else check_mask(active, v, "active")
        self.flux = EdgeFlux(grid_edges(H, W, device=v.device), H * W)
        theta = canonical_theta(v.flatten(-2), self.flux.edges)
        if self.active is not None:
            theta = theta * edge_drift_mask(self.active.flatten(-2), self.flux.edges, edge_rule)
        self.theta = theta

    def conductance(self, u: Tensor) -> Tensor:
        """Edge conductance ``(B, C, E)`` at the state ``u (B, C, H, W)``: ``1 / h²`` (a broadcast
        view, no storage)."""
        return self.theta.new_full((1,), 1.0 / self.h ** 2).expand_as(self.theta)

    def coefficients(self, u: Tensor) -> tuple[Tensor, Tensor]:
        """``(c, theta)``, each ``(B, C, E)``, of the operator ``A(u)`` of the state ``u``."""
        return self.conductance(u), self.theta
