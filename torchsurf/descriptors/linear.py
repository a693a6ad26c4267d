"""Dirichlet-eliminated normal equations of the linear decoders (spec ch. 3 §6.1-§6.2).

For an operator ``A`` (V, V), kept rows ``R``, free vertices ``F`` and fixed ``B``:
``(A_RF^T A_RF + mu S_F^T S_F) V_F = A_RF^T (D_R - A_RB V_B) + mu S_F^T v̄``,
one SPD matrix for the three coordinates and for the whole (block-diagonal) batch, factored once.
"""

from __future__ import annotations

import torch

from ..linalg import Restriction, SparseMatrix, add_diagonal, factorize, gram, spmm
from ..ops.geometry import rowdot
from .constraints import SoftConstraints


class LinearDecoder:
    """Solves ``min 1/2 |(A V - D)_R|^2 + mu/2 |S V - v̄|^2`` with ``V_B`` fixed, for any ``D``.

    Args:
        A: (V, V) coalesced COO operator (``L_w`` or ``N_w``).
        rows: (V,) bool rows kept in the least-squares stack.
        fixed: (V,) bool Dirichlet vertices; fixed_positions: (V, 3), used where fixed.
        cons: checked :class:`SoftConstraints`.

    Raises:
        SolverError: the normal matrix is singular (from the factorization).
    """

    def __init__(self, A: torch.Tensor, rows: torch.Tensor, fixed: torch.Tensor, fixed_positions: torch.Tensor,
                 cons: SoftConstraints):
        free = ~fixed
        self.A, self.rows, self.free, self.cons = A, rows, free, cons
        self.free_ids = torch.nonzero(free).reshape(-1)
        self.base = torch.where(fixed[:, None], fixed_positions, torch.zeros_like(fixed_positions))
        A_RF, A_RFt = Restriction(A.indices(), rows, free)(A)
        self.A_RFt = SparseMatrix.from_coo(A_RFt)
        n = self.base.shape[0]
        self.penalty_diag = cons.diagonal(n, self.base)[free]
        self.factor = factorize(add_diagonal(gram(A_RF, A_RFt), self.penalty_diag)) if self.free_ids.numel() else None
        self.penalty_rhs = cons.rhs(n)[free]

    def solve(self, D: torch.Tensor) -> torch.Tensor:
        """(V, 3) minimiser for descriptor values ``D`` (V, 3) (rows outside ``R`` unused).

        A solve from ``V_F = 0`` and one correction on the residual of the unsquared system
        (corrected semi-normal equations), which recovers the accuracy that forming ``A^T A``
        loses (round trip of homer, 6k vertices and 4 anchors: 9e-10 -> 1e-14 relative).
        """
        V = self.base
        for _ in range(2 if self.factor is not None else 0):
            res = (D - spmm(self.A, V))[self.rows].contiguous()
            rhs = self.A_RFt.matmul(res) + self.penalty_rhs - self.penalty_diag[:, None] * V[self.free_ids]
            V = V.index_add(0, self.free_ids, self.factor.solve(rhs))
        return V

    def terms(self, V: torch.Tensor, D: torch.Tensor, vertex_batch: torch.Tensor, n_meshes: int
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,) ``1/2 |(A V - D)_R|^2`` and (B,) penalty per mesh."""
        res = (spmm(self.A, V) - D)[self.rows]
        fid = V.new_zeros(n_meshes).index_add_(0, vertex_batch[self.rows], 0.5 * rowdot(res, res))
        return fid, self.cons.penalty(V, vertex_batch, n_meshes)
