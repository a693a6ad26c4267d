"""Sub-matrices ``A[rows][:, cols]`` on a fixed sparsity pattern, and ``AᵀA`` products: the
Dirichlet elimination and normal equations of least-squares solves."""

from __future__ import annotations

import torch

from .pattern import SparsityPattern


class Restriction:
    """``A[rows][:, cols]`` and its transpose for matrices on one coalesced pattern.

    The index work (and the transpose's sort) runs once; the compacting index maps are
    increasing, so the kept entries stay in row-major order.

    Args:
        indices: (2, nnz) coalesced indices of the pattern; rows, cols: bool masks to keep.
    """

    def __init__(self, indices: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor):
        i, j = indices
        # positions of the kept entries (gathers by position beat boolean-mask indexing ~5x)
        self.keep = (rows[i] & cols[j]).nonzero()[:, 0]
        new_row = torch.cumsum(rows.long(), 0) - 1
        new_col = torch.cumsum(cols.long(), 0) - 1
        index = torch.stack([new_row[i[self.keep]], new_col[j[self.keep]]])
        self.pattern = SparsityPattern(index, (int(rows.sum()), int(cols.sum())))
        self.t_pattern, self.perm = self.pattern.transpose

    def __call__(self, A: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Coalesced COO ``A[rows][:, cols]`` and its transpose, for ``A`` on the pattern."""
        values = A.values()[self.keep]
        return self.pattern.coo(values), self.t_pattern.coo(values[self.perm])


def gram(A: torch.Tensor, At: torch.Tensor | None = None) -> torch.Tensor:
    """(n, n) coalesced COO ``A^T A`` of a coalesced COO ``A`` (m, n); ``At``: its transpose
    when already at hand (e.g. from :class:`Restriction`).

    The COO product returns sorted entries on the CPU; the CSR product does not sort columns yet
    flags its COO conversion as coalesced (torch 2.13), which breaks pattern caching. Off the CPU
    the product is rebuilt unflagged, so that ``coalesce`` really sorts it.
    """
    A = A.detach()
    At = A.t().coalesce() if At is None else At.detach()
    H = torch.sparse.mm(At, A)
    if H.device.type != "cpu":
        H = torch.sparse_coo_tensor(H._indices(), H._values(), H.shape, check_invariants=False)
    return H.coalesce()
