"""Sparse matrix products and conversions.

Matrices enter as coalesced 2-D ``torch.sparse_coo_tensor`` (the assembly format of the mesh
operators: ``indices`` (2, nnz) sorted row-major, ``values`` (nnz,)). Products run through CSR
with int32 indices, the fastest torch kernel on CPU (multi-threaded) and the cuSPARSE path on
CUDA. Gradients w.r.t. the values are edge-wise gathers, one number per stored entry, never a
dense (n, n) matrix.
"""

from __future__ import annotations


import numpy as np
import scipy.sparse
import torch

from ..errors import InputError
from .pattern import SparsityPattern, pattern_of

_INT32_MAX = 2**31 - 1


def check_coo(A, name: str = "A", square: bool = False) -> torch.Tensor:
    """Validate a sparse COO matrix and return it coalesced (duplicates summed).

    Raises :class:`InputError` unless ``A`` is a 2-D floating-point ``torch.sparse_coo_tensor``
    with finite values (and square when ``square``).
    """
    if not isinstance(A, torch.Tensor) or A.layout != torch.sparse_coo:
        kind = A.layout if isinstance(A, torch.Tensor) else type(A).__name__
        raise InputError(f"{name} must be a torch.sparse_coo_tensor, got {kind}")
    if A.sparse_dim() != 2 or A.dense_dim() != 0:
        raise InputError(f"{name} must be a 2-D sparse matrix, got shape {tuple(A.shape)} "
                         f"({A.sparse_dim()} sparse, {A.dense_dim()} dense dims)")
    if not A.dtype.is_floating_point:
        raise InputError(f"{name} must have a floating-point dtype, got {A.dtype}")
    if square and A.shape[0] != A.shape[1]:
        raise InputError(f"{name} must be square, got shape {tuple(A.shape)}")
    if not A.is_coalesced():
        A = A.coalesce()
    _check_finite_values(A.indices(), A.values(), name)
    return A


def _all_finite(T: torch.Tensor) -> bool:
    # A NaN or inf anywhere makes the sum non-finite; only then (or on overflow) scan elementwise.
    T = T.detach()
    return bool(torch.isfinite(T.sum())) or bool(torch.isfinite(T).all())


def _check_finite_values(indices: torch.Tensor, values: torch.Tensor, name: str) -> None:
    if not _all_finite(values):
        bad = ~torch.isfinite(values.detach())
        k = int(bad.nonzero()[0, 0])
        i, j = (int(t) for t in indices[:, k])
        raise InputError(f"{name} has {int(bad.sum())} non-finite values "
                         f"(first at entry ({i}, {j}))")


def check_dense(X, rows: int, like: torch.Tensor, name: str = "X") -> torch.Tensor:
    """Validate a dense (rows,) or (rows, k) operand matching ``like``'s dtype and device.

    Non-finite entries are not scanned here; callers that need it check them.
    """
    if not isinstance(X, torch.Tensor) or X.layout != torch.strided:
        raise InputError(f"{name} must be a dense torch.Tensor, got "
                         f"{X.layout if isinstance(X, torch.Tensor) else type(X).__name__}")
    if X.dim() not in (1, 2) or X.shape[0] != rows:
        raise InputError(f"{name} must have shape ({rows},) or ({rows}, k), got {tuple(X.shape)}")
    if X.dtype != like.dtype:
        raise InputError(f"{name} has dtype {X.dtype} but the matrix has {like.dtype}")
    if X.device != like.device:
        raise InputError(f"{name} is on {X.device} but the matrix is on {like.device}")
    return X


def check_finite(X: torch.Tensor, name: str) -> None:
    """Raise :class:`InputError` if the dense tensor ``X`` has NaN or infinite entries."""
    if not _all_finite(X):
        bad = ~torch.isfinite(X.detach())
        first = tuple(int(t) for t in bad.nonzero()[0])
        raise InputError(f"{name} has {int(bad.sum())} non-finite entries (first at {first})")


def edge_dot(U: torch.Tensor, V: torch.Tensor, row: torch.Tensor, col: torch.Tensor):
    """``(U[row] * V[col]).sum(-1)`` for U (m, k), V (n, k): one number per stored entry."""
    ones = torch.ones(U.shape[1], dtype=U.dtype, device=U.device)
    # On contiguous rows, index_select and a gemv are ~3x faster than fancy indexing and a sum
    # over a short last dim (an expanded gradient, e.g. from .sum(), is 10x slower to gather).
    return (U.contiguous().index_select(0, row) * V.contiguous().index_select(0, col)) @ ones


def csr_mm(csr: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """csr @ X for X (n,) or (n, k), through the fastest torch kernel for X's layout."""
    if X.dim() == 1 or X.stride(0) != 1 or X.device.type != "cpu":
        return csr @ X.contiguous()  # mm on column-major X is ~2.5x slower than on row-major
    # One column, or column-major X on the CPU (the Krylov solvers' work layout): the CSR mv
    # kernel per column beats mm (and a copy), and the result keeps the layout.
    Y = torch.empty(X.shape[1], csr.shape[0], dtype=X.dtype, device=X.device)
    for j in range(X.shape[1]):
        torch.mv(csr, X[:, j], out=Y[j])
    return Y.t()


class _SpMM(torch.autograd.Function):
    """Y = A X with A given by (pattern, values); differentiable w.r.t. values and X."""

    @staticmethod
    def forward(ctx, values, X, pattern):
        ctx.save_for_backward(values, X)
        ctx.pattern = pattern
        return csr_mm(pattern.csr(values), X)

    @staticmethod
    def backward(ctx, G):
        values, X = ctx.saved_tensors
        pattern = ctx.pattern
        grad_values = grad_X = None
        if ctx.needs_input_grad[0]:
            # dL/dA_ij = G_i . X_j, only at stored entries.
            grad_values = edge_dot(G, X, pattern.indices[0], pattern.indices[1])
        if ctx.needs_input_grad[1]:
            t_pattern, perm = pattern.transpose
            grad_X = _SpMM.apply(values[perm], G, t_pattern)
        return grad_values, grad_X, None


def spmm(A: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """Sparse-dense product ``A @ X``, differentiable w.r.t. ``A.values()`` and ``X``.

    Args:
        A: sparse COO matrix (m, n); coalesced first if it is not.
        X: dense (n,) or (n, k), same dtype and device as ``A``.

    Returns:
        (m,) or (m, k) dense product.

    The gradient w.r.t. the values is ``(G[row] * X[col]).sum(-1)`` (one entry per stored
    value) and flows back through ``A.values()`` to whatever built them; the gradient w.r.t.
    ``X`` is ``A^T G``. Both are themselves differentiable (double backward works). Operators
    built on a cached :class:`~torchsurf.linalg.pattern.SparsityPattern` (all torchsurf mesh
    operators) reuse its CSR indices and transpose. For many products with fixed values,
    :class:`SparseMatrix` skips even the per-call CSR assembly.
    """
    A = check_coo(A)
    check_dense(X, A.shape[1], A)
    check_finite(X, "X")
    X2 = X.unsqueeze(1) if X.dim() == 1 else X
    Y = _SpMM.apply(A.values(), X2, pattern_of(A))
    return Y.squeeze(1) if X.dim() == 1 else Y


class _Matmul(torch.autograd.Function):
    """Y = M X for a prepared SparseMatrix M; backward is the transposed product."""

    @staticmethod
    def forward(ctx, matrix, X):
        ctx.matrix = matrix
        return csr_mm(matrix._csr, X)

    @staticmethod
    def backward(ctx, G):
        return None, ctx.matrix.t().matmul(G)


class SparseMatrix:
    """A fixed sparse matrix prepared for repeated products (CSR, int32 indices).

    Build with :meth:`from_coo` or :meth:`from_csr`. The values are copied out of the autograd
    graph: products are differentiable w.r.t. the dense operand only (use :func:`spmm` for
    gradients w.r.t. the values). The transpose is built on first use and cached.

    Attributes:
        shape: (m, n).
    """

    def __init__(self, csr: torch.Tensor):
        self._csr = csr
        self._t: SparseMatrix | None = None

    @classmethod
    def from_coo(cls, A: torch.Tensor) -> "SparseMatrix":
        """Prepare a sparse COO matrix (m, n); duplicates are summed."""
        A = check_coo(A)
        return cls(pattern_of(A).csr(A.values().detach()))

    @classmethod
    def from_csr(cls, A: torch.Tensor) -> "SparseMatrix":
        """Prepare a ``torch.sparse_csr_tensor`` (m, n) with sorted, unique column indices."""
        if not isinstance(A, torch.Tensor) or A.layout != torch.sparse_csr:
            raise InputError(f"A must be a torch.sparse_csr_tensor, got "
                             f"{A.layout if isinstance(A, torch.Tensor) else type(A).__name__}")
        return cls.from_coo(A.detach().to_sparse_coo())

    @property
    def shape(self) -> torch.Size:
        return self._csr.shape

    @property
    def csr(self) -> torch.Tensor:
        """The ``torch.sparse_csr_tensor`` (int32 indices where they fit)."""
        return self._csr

    @property
    def dtype(self) -> torch.dtype:
        return self._csr.dtype

    @property
    def device(self) -> torch.device:
        return self._csr.device

    @property
    def nnz(self) -> int:
        return self._csr._nnz()

    def __repr__(self) -> str:
        return (f"SparseMatrix(shape={tuple(self.shape)}, nnz={self.nnz}, dtype={self.dtype}, "
                f"device={self.device})")

    def matmul(self, X: torch.Tensor) -> torch.Tensor:
        """``self @ X`` for dense X (n,) or (n, k); differentiable w.r.t. X.

        X is not scanned for non-finite entries (this is the hot path of iterative solvers).
        """
        check_dense(X, self.shape[1], self._csr)
        return _Matmul.apply(self, X)

    __matmul__ = matmul

    def t(self) -> "SparseMatrix":
        """The transposed matrix (n, m), built once and cached (its own transpose is ``self``)."""
        if self._t is None:
            A = self.to_coo()
            t_pattern, perm = SparsityPattern(A.indices(), A.shape).transpose
            self._t = SparseMatrix(t_pattern.csr(A.values()[perm]))
            self._t._t = self
        return self._t

    def to_coo(self) -> torch.Tensor:
        """The matrix as a coalesced ``torch.sparse_coo_tensor``."""
        return self._csr.to_sparse_coo()

    def diagonal(self) -> torch.Tensor:
        """The main diagonal (min(m, n),); zeros where no entry is stored."""
        A = self.to_coo()
        row, col = A.indices()
        on = row == col
        d = torch.zeros(min(self.shape), dtype=self.dtype, device=self.device)
        return d.index_put_((row[on],), A.values()[on])

    def to_scipy(self) -> scipy.sparse.csr_matrix:
        """The matrix as a ``scipy.sparse.csr_matrix`` (on the CPU)."""
        return to_scipy(self._csr)


def to_scipy(A) -> scipy.sparse.csr_matrix:
    """Convert a torch sparse COO or CSR matrix, or a :class:`SparseMatrix`, to scipy CSR.

    Values are detached and copied to the CPU; duplicates of an uncoalesced COO are summed.
    """
    if isinstance(A, SparseMatrix):
        A = A._csr
    if not isinstance(A, torch.Tensor) or A.layout not in (torch.sparse_coo, torch.sparse_csr) \
            or A.dim() != 2:
        raise InputError(f"to_scipy needs a 2-D torch sparse COO/CSR matrix or SparseMatrix, got "
                         f"{A.layout if isinstance(A, torch.Tensor) else type(A).__name__}")
    A = A.detach()
    if A.layout == torch.sparse_coo:
        A = A.coalesce()
        crow = torch._convert_indices_from_coo_to_csr(A.indices()[0], A.shape[0])
        col, values = A.indices()[1], A.values()
    else:
        crow, col, values = A.crow_indices(), A.col_indices(), A.values()
    itype = np.int32 if max(A.shape[0], A.shape[1], values.numel()) <= _INT32_MAX else np.int64
    return scipy.sparse.csr_matrix(
        (values.cpu().numpy(), col.cpu().numpy().astype(itype), crow.cpu().numpy().astype(itype)),
        shape=tuple(A.shape))


def from_scipy(S, dtype: torch.dtype = torch.float64, device=None) -> torch.Tensor:
    """Convert a scipy sparse matrix (any format) to a coalesced ``torch.sparse_coo_tensor``.

    Args:
        S: scipy sparse matrix or array (m, n); duplicates are summed.
        dtype: floating-point dtype of the result.
        device: device of the result (CPU when ``None``).
    """
    if not scipy.sparse.issparse(S) or S.ndim != 2:
        raise InputError(f"from_scipy needs a 2-D scipy sparse matrix, got {type(S).__name__}")
    if not dtype.is_floating_point:
        raise InputError(f"dtype must be floating point, got {dtype}")
    S = scipy.sparse.csr_matrix(S, copy=True)
    S.sum_duplicates()  # also sorts the column indices of every row
    row = np.repeat(np.arange(S.shape[0], dtype=np.int64), np.diff(S.indptr))
    indices = torch.from_numpy(np.stack([row, S.indices.astype(np.int64)]))
    values = torch.from_numpy(S.data).to(dtype)
    return torch.sparse_coo_tensor(indices, values, S.shape, device=device,
                                   is_coalesced=True, check_invariants=False)


def add_diagonal(A: torch.Tensor, d: torch.Tensor | float, scale: torch.Tensor | float = 1.0) -> torch.Tensor:
    """``scale * A + diag(d)`` as a coalesced COO, differentiable in ``A.values()``, ``d`` and ``scale``.

    Args:
        A: square sparse COO (n, n).
        d: (n,) diagonal to add, or a scalar (``d * I``).
        scale: scalar or (n,) per-row factor applied to ``A`` first (e.g. a per-mesh time step).

    When ``A`` already stores every diagonal entry (all torchsurf Laplacians do) the pattern is
    reused and nothing is re-sorted; otherwise the diagonal is merged with one coalesce.
    """
    A = check_coo(A, square=True)
    n = A.shape[0]
    rows, cols = A.indices()
    d = torch.as_tensor(d, dtype=A.dtype, device=A.device).expand(n)
    scale = torch.as_tensor(scale, dtype=A.dtype, device=A.device)
    values = A.values() * (scale[rows] if scale.dim() == 1 else scale)
    on_diag = torch.nonzero(rows == cols).reshape(-1)
    if on_diag.numel() == n:  # coalesced order: the k-th diagonal entry is row k
        return pattern_of(A).coo(values.index_add(0, on_diag, d))
    ar = torch.arange(n, device=A.device)
    merged = torch.sparse_coo_tensor(torch.cat([A.indices(), torch.stack([ar, ar])], 1),
                                     torch.cat([values, d]), A.shape, check_invariants=False)
    return merged.coalesce()
