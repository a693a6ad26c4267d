"""Sparse linear algebra: products, Krylov solvers and cached direct solves.

A lower layer than the mesh operators: it depends on torch, numpy, scipy and cholespy only (and
on scikit-sparse when installed). Matrices are coalesced 2-D ``torch.sparse_coo_tensor``.
"""

from .direct import Factorization, cache_info, cholmod_available, clear_cache, factorize, solve
from .krylov import KrylovResult, bicgstab, cg
from .restriction import Restriction, gram
from .sparse import SparseMatrix, add_diagonal, from_scipy, spmm, to_scipy

__all__ = [
    "spmm", "SparseMatrix", "add_diagonal", "to_scipy", "from_scipy",
    "cg", "bicgstab", "KrylovResult", "Restriction", "gram",
    "solve", "factorize", "Factorization", "cache_info", "clear_cache", "cholmod_available",
]
