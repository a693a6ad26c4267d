"""Sparsity patterns whose derived index data (CSR rows, transpose) is computed once.

Mesh operators refill the values of a fixed pattern every iteration. A COO tensor built by
:meth:`SparsityPattern.coo` remembers its pattern, so products with it reuse the CSR indices and
the transpose permutation instead of rebuilding them (a sort over all entries) on every call,
and its construction has a cheap backward (torch's generic one runs ``sparse_mask``, measured at
~5x the cost of the whole forward product on a 650k-face Laplacian).
"""

from __future__ import annotations

import warnings
from functools import cached_property

import torch

_INT32_MAX = 2**31 - 1
_TAG = "_torchsurf_pattern"


class SparsityPattern:
    """A coalesced pattern: ``indices`` (2, nnz) unique and sorted row-major, ``shape`` (m, n)."""

    def __init__(self, indices: torch.Tensor, shape):
        self.indices = indices
        self.shape = (int(shape[0]), int(shape[1]))

    @property
    def nnz(self) -> int:
        return self.indices.shape[1]

    @cached_property
    def csr_index(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(crow, col)`` of the CSR form, int32 unless the sizes need int64."""
        m, n = self.shape
        small = max(m, n, self.nnz) <= _INT32_MAX
        crow = torch._convert_indices_from_coo_to_csr(self.indices[0], m, out_int32=small)
        return crow, self.indices[1].to(torch.int32 if small else torch.int64)

    @cached_property
    def transpose(self) -> tuple["SparsityPattern", torch.Tensor]:
        """The pattern of ``A^T`` and the permutation taking ``A``'s values to it."""
        # Row-major sorted entries: a stable sort by column gives A^T's row-major order (on
        # int32 keys where they fit: twice as fast as on int64 on the CPU).
        col = self.indices[1]
        perm = torch.argsort(col.to(torch.int32) if self.shape[1] <= _INT32_MAX else col, stable=True)
        return SparsityPattern(self.indices[:, perm].flip(0), self.shape[::-1]), perm

    def csr(self, values: torch.Tensor) -> torch.Tensor:
        """``torch.sparse_csr_tensor`` with these values (not differentiable: use in kernels)."""
        crow, col = self.csr_index
        with warnings.catch_warnings():  # torch flags sparse CSR as "beta" on first use
            warnings.simplefilter("ignore", UserWarning)
            return torch.sparse_csr_tensor(crow, col, values, self.shape, check_invariants=False)

    def coo(self, values: torch.Tensor) -> torch.Tensor:
        """Coalesced ``torch.sparse_coo_tensor`` with ``values`` (nnz,), differentiable in them
        and tagged with this pattern (see :func:`pattern_of`)."""
        A = _BuildCOO.apply(self.indices, values, self.shape)
        setattr(A, _TAG, self)
        return A


def pattern_of(A: torch.Tensor) -> SparsityPattern:
    """The pattern ``A`` was built from, or a new one for its (coalesced) indices."""
    p = getattr(A, _TAG, None)
    return p if p is not None else SparsityPattern(A.indices(), A.shape)


class _BuildCOO(torch.autograd.Function):
    """values -> coalesced COO; backward reads the gradient's values at the same entries."""

    @staticmethod
    def forward(ctx, indices, values, shape):
        ctx.save_for_backward(indices)
        return torch.sparse_coo_tensor(indices, values, shape, is_coalesced=True, check_invariants=False)

    @staticmethod
    def backward(ctx, G):
        (indices,) = ctx.saved_tensors
        if G.layout == torch.strided:
            return None, G[indices[0], indices[1]], None
        G = G.coalesce()
        if G._nnz() == indices.shape[1] and torch.equal(G._indices(), indices):
            return None, G._values(), None
        mask = torch.sparse_coo_tensor(indices, torch.ones(indices.shape[1], dtype=G.dtype, device=G.device),
                                       G.shape, is_coalesced=True, check_invariants=False)
        return None, G.sparse_mask(mask)._values(), None
