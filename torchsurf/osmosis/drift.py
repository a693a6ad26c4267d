"""Drift fields of osmosis from a guidance image ``v > 0`` (canonical ``d = ∇v / v``), and the
masks that switch the drift off on a band (shadow boundary) or keep it only on an edge set
(compact data), spec §1.2.

Two discretisations coexist and must not be merged (spec §7.3): on graph edges the drift is
the dimensionless ``theta_pq = (v_q - v_p) / (v_q + v_p)`` (``= h d / 2`` for the staggered
``d = 2 (v_q - v_p) / (h (v_q + v_p))``), which makes ``v`` an exact steady state of the
edge-flux operator; at pixel centres (inside the non-linear diffusivity) it is
``central_gradient(v) / v``.
"""

from __future__ import annotations

from torch import Tensor

from ..errors import InputError
from .grid import central_gradient

EDGE_RULES = ("first", "both", "any")


def canonical_theta(v: Tensor, edges: Tensor) -> Tensor:
    """Canonical edge drift ``(v_q - v_p) / (v_q + v_p)`` ``(..., E)`` of node values
    ``v (..., n) > 0`` on ``edges (2, E)`` (antisymmetric: swapping p and q flips the sign)."""
    vp, vq = v[..., edges[0]], v[..., edges[1]]
    return (vq - vp) / (vq + vp)


def edge_drift_mask(active: Tensor, edges: Tensor, rule: str = "first") -> Tensor:
    """Which edges keep their drift, ``(..., E)`` bool, from the drift-active nodes
    ``active (..., n)`` bool.

    Rules: ``"first"`` -- ``edges[0]`` (the upper / left pixel of a grid edge) is active, as the
    authors' code does (spec §5.6); ``"both"`` -- both endpoints, as the thesis's graph version;
    ``"any"`` -- at least one endpoint.
    """
    if rule not in EDGE_RULES:
        raise InputError(f"edge_rule must be one of {EDGE_RULES}, got {rule!r}")
    ap, aq = active[..., edges[0]], active[..., edges[1]]
    return ap if rule == "first" else (ap & aq if rule == "both" else ap | aq)


def pixel_drift(v: Tensor, active: Tensor | None = None, boundary: str = "rc_zero", h: float = 1.0) -> Tensor:
    """Pixel-centred canonical drift ``central_gradient(v) / v`` ``(B, C, 2, H, W)`` of
    ``v (B, C, H, W) > 0``, zero on pixels where ``active (B, 1, H, W)`` is ``False``."""
    d = central_gradient(v, boundary, h) / v[:, :, None]
    return d if active is None else d * active[:, :, None]
