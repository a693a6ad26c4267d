"""Eigenvalue estimates and quality measures of computed p-eigenpairs (spec §5).

* ``lambda_Rp = R_p(f)`` (4.33), see :func:`~torchsurf.spectral.p_rayleigh_quotient`;
* ``lambda_OLS``: slope of the orthogonal least-squares line ``y = lambda x`` through the
  origin of the points ``(psi_p(f_i), (-Delta_p f)_i)`` (4.34)-(4.36), and its RMSR, the RMS
  orthogonal distance of the points to that line (0 exactly at an eigenpair);
* pOrth: ``max_{j < i} |<psi_p(f_i), psi_p(f_j)>|``.

RMSR and pOrth are not scale invariant (they scale like ``|c|^(p-1)`` per factor under
``f -> c f``), so both are evaluated at ``||f||_p = 1`` (spec §5, library rule).
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError
from ..loop import item_sum
from ..structures.graphs import Graphs
from .plaplacian import Exponent, check_exponent, p_laplacian, p_norm_p, psi


def p_normalize(graphs: Graphs, f: Tensor, p: Exponent) -> Tensor:
    """``(N,)`` ``f / ||f||_p`` per graph."""
    pt = check_exponent(graphs, p)
    return f / (p_norm_p(graphs, f, pt) ** (1 / pt))[graphs.vertex_batch]


def ols_eigenvalue(graphs: Graphs, f: Tensor, p: Exponent) -> tuple[Tensor, Tensor]:
    """Orthogonal least-squares eigenvalue and its RMSR, ``(B,)`` each, at ``||f||_p = 1``.

    With ``x = psi_p(f)``, ``y = -Delta_p f`` and the uncentred moments ``S_xx, S_xy, S_yy``,
    ``lambda_OLS = b / a`` for the leading eigenvector ``(a, b)`` of ``[[S_xx, S_xy], [S_xy, S_yy]]``
    and ``RMSR = sqrt(sigma_min / n)``. A constant ``f`` (``y = 0``) gives ``lambda = 0``.
    """
    pt = check_exponent(graphs, p)
    vb, B = graphs.vertex_batch, len(graphs)
    f = p_normalize(graphs, f, pt)
    x, y = psi(f, pt[vb]), p_laplacian(graphs, f, pt)
    sxx, sxy, syy = item_sum(x * x, vb, B), item_sum(x * y, vb, B), item_sum(y * y, vb, B)
    half_gap = torch.sqrt(((syy - sxx) / 2) ** 2 + sxy ** 2)
    sigma_min = ((sxx + syy) / 2 - half_gap).clamp_min(0)
    # leading eigenvector (sxy, sigma_max - sxx): slope (sigma_max - sxx) / sxy, written without cancellation
    top = (syy - sxx) / 2 + half_gap
    lam = torch.where(sxy != 0, top / torch.where(sxy != 0, sxy, 1.0), torch.zeros_like(sxy))
    lam = torch.where((sxy == 0) & (syy > sxx), torch.full_like(lam, float("inf")), lam)
    return lam, torch.sqrt(sigma_min / graphs.num_verts_per_graph.to(f))


def p_orthogonality(graphs: Graphs, F: Tensor, p: Exponent) -> Tensor:
    """``(B, K)`` pOrth of each column: ``pOrth[:, i] = max_{j < i} |<psi_p(f_i), psi_p(f_j)>|``
    (0 for column 0), all columns at ``||f||_p = 1``.

    Args:
        F: ``(N, K)`` packed vertex functions, column ``i`` the ``i``-th eigenvector of each graph.
    """
    if F.dim() != 2 or F.shape[0] != graphs.n_verts:
        raise InputError(f"F must be ({graphs.n_verts}, K), got {tuple(F.shape)}")
    pt = check_exponent(graphs, p)
    vb, B, K = graphs.vertex_batch, len(graphs), F.shape[1]
    X = torch.stack([psi(p_normalize(graphs, F[:, i], pt), pt[vb]) for i in range(K)], 1)
    gram = torch.zeros(B, K, K, dtype=F.dtype, device=F.device).index_add_(
        0, vb, X[:, :, None] * X[:, None, :]).abs()
    lower = torch.tril(gram, diagonal=-1)
    return lower.amax(dim=2)
