"""Per-graph orthonormal bases and the projection onto their orthogonal complement (Prop 4.3.1,
(4.44)-(4.48)), for packed vertex functions of a graph union.

A basis is an ``(N, K)`` tensor whose column ``k`` holds, on the vertices of every graph ``b``,
that graph's ``k``-th unit vector (columns of different graphs live on disjoint rows), so the
projection ``z - Psi (Psi^T z)`` costs ``O(N K)`` for the whole batch.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..loop import item_sum


def coefficients(basis: Tensor, z: Tensor, owner: Tensor, n_items: int) -> Tensor:
    """``(B, K)`` per-graph inner products ``<Psi_k, z>`` of ``basis`` ``(N, K)`` and ``z`` ``(N,)``."""
    return torch.zeros(n_items, basis.shape[1], dtype=z.dtype, device=z.device).index_add_(
        0, owner, basis * z[:, None])


def project_out(basis: Tensor, z: Tensor, owner: Tensor, n_items: int) -> Tensor:
    """``(N,)`` ``z - Psi Psi^T z`` per graph: the orthogonal projection onto ``{x : Psi^T x = 0}``
    (``basis`` orthonormal per graph); applied twice (CGS2) so orthogonality holds to rounding
    also for many columns (spec §2.4)."""
    for _ in range(2):
        z = z - (basis * coefficients(basis, z, owner, n_items)[owner]).sum(1)
    return z


def append_orthonormal(basis: Tensor, v: Tensor, owner: Tensor, n_items: int) -> Tensor:
    """``(N, K+1)``: ``basis`` with ``v`` ``(N,)`` orthogonalised against it and normalised per graph."""
    v = project_out(basis, v, owner, n_items)
    norm = item_sum(v * v, owner, n_items).sqrt()
    return torch.cat([basis, (v / norm[owner])[:, None]], 1)


def scaled_basis(basis: Tensor, scale: Tensor, owner: Tensor, n_items: int) -> Tensor:
    """``(N, K)`` per-graph orthonormal basis of the span of ``diag(scale) basis``
    (``scale`` ``(N,)``, e.g. ``D^{-1/2}`` for the D-weighted projection of M-ADMM's t-step)."""
    out = basis[:, :0]
    for k in range(basis.shape[1]):
        out = append_orthonormal(out, basis[:, k] * scale, owner, n_items)
    return out
