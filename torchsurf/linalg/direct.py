"""Direct sparse solves with cached factorizations, differentiable w.r.t. the values and B.

Backends:
    ``"cholmod"``: CHOLMOD through scikit-sparse (optional; 0.4 and 0.5 APIs). The symbolic
        analysis runs once per sparsity pattern (and mode); new values only redo the numeric
        factorization. Runs on the CPU. ``mode="supernodal"`` (default, LL^T with dense
        blocks) factors fastest when the fill is large; ``mode="simplicial"`` (LDL^T, checked
        for ``D > 0``, AMD ordering; scikit-sparse 0.4, 0.5 keeps the supernodal factor) factors
        moderate fill faster and solves a few right-hand sides about 2x faster: the choice for a
        factorization that serves many solves (a preconditioner). Its analysis skips the METIS
        try of CHOLMOD's default ordering, which costs more than it saves on surface meshes.
    ``"cholespy"``: CHOLMOD inside the cholespy wheel. Factors on the CPU and solves on the
        matrix's device (CPU or CUDA); every new matrix is analysed and factored from scratch.
    ``"superlu"``: scipy's SuperLU (LU with partial pivoting; COLAMD ordering, or with
        scikit-sparse 0.4 CHOLMOD's AMD ordering of a structurally symmetric pattern, about 2x
        faster on mesh operators): any nonsingular matrix, slowest on large meshes. Runs on the CPU.
    ``"auto"``: symmetric with a positive diagonal -> cholmod if importable and A is on the
        CPU, else cholespy; if the Cholesky factorization finds A not positive definite, or A is
        not symmetric -> superlu. :attr:`Factorization.backend` says which one ran.

Devices: the factorization always runs on the host (the matrix is copied to the CPU once per
factorization). cholespy then solves on the matrix's device; cholmod and superlu copy every
right-hand side to the CPU and the solution back. Results (and gradients) are always on the
input's device. For a solve that never leaves the GPU use the iterative
:func:`~torchsurf.linalg.cg` (SPD) or :func:`~torchsurf.linalg.bicgstab`.

Cache: the last :data:`CACHE_SIZE` factorizations are kept (least recently used dropped
first), keyed by the exact pattern and values, dtype, device, requested backend and mode; as
many patterns keep their CHOLMOD symbolic analyses. A factorization of a large mesh can take
gigabytes: lower ``CACHE_SIZE`` (0 disables caching) or call :func:`clear_cache`.
:func:`cache_info` counts hits, numeric factorizations and symbolic analyses.
"""

from __future__ import annotations

import atexit
import functools
import threading

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch
from torch.autograd.function import once_differentiable

from ..errors import InputError, SolverError, format_indices
from .pattern import SparsityPattern
from .sparse import check_coo, check_dense, check_finite, edge_dot

BACKENDS = ("auto", "cholmod", "cholespy", "superlu")
MODES = ("supernodal", "simplicial")
#: CHOLMOD's fill-reducing ordering per mode (scikit-sparse 0.4 names; 0.5 keeps its default)
ORDERING = {"supernodal": "default", "simplicial": "amd"}
CACHE_SIZE = 4

_lock = threading.Lock()
_patterns: list["_Pattern"] = []  # most recently used last
_factors: list["Factorization"] = []
_stats = {"hits": 0, "factorizations": 0, "analyses": 0}


class _NotPositiveDefinite(Exception):
    """A Cholesky backend met a non-positive pivot."""


@functools.cache
def _cholmod():
    """The ``sksparse.cholmod`` module, or ``None`` when scikit-sparse is not installed."""
    try:
        from sksparse import cholmod
    except ImportError:
        return None
    return cholmod


def cholmod_available() -> bool:
    """Whether the ``"cholmod"`` backend (scikit-sparse) can be used."""
    return _cholmod() is not None


def _count(key: str) -> None:
    with _lock:
        _stats[key] += 1


class _Pattern:
    """A sparsity pattern (n, n) with what every factorization of it shares."""

    def __init__(self, indices: torch.Tensor, n: int):
        self.indices = indices.clone()
        self.n = n
        t_pattern, self.perm = SparsityPattern(indices, (n, n)).transpose
        self.symmetric = torch.equal(t_pattern.indices, indices)
        self.diag = (indices[0] == indices[1]).nonzero()[:, 0]
        self.symbolic = {}  # CHOLMOD analysis per mode (and SuperLU's AMD order), made on first use

    def matches(self, indices: torch.Tensor, n: int) -> bool:
        return (self.n == n and self.indices.shape == indices.shape
                and self.indices.device == indices.device and torch.equal(self.indices, indices))

    def csc(self, values: torch.Tensor, sparse_array: bool = False):
        """scipy CSC of the matrix (float64 for CHOLMOD, the values' dtype otherwise)."""
        row, col = self.indices.cpu().numpy()
        cls = scipy.sparse.csc_array if sparse_array else scipy.sparse.csc_matrix
        return cls((values.cpu().numpy(), (row, col)), shape=(self.n, self.n))

    def symmetric_values(self, values: torch.Tensor) -> bool:
        if not self.symmetric:
            return False
        scale = float(values.abs().max()) if values.numel() else 0.0
        gap = float((values - values[self.perm]).abs().max()) if values.numel() else 0.0
        return gap <= 100 * torch.finfo(values.dtype).eps * scale

    def nonpositive_diagonal(self, values: torch.Tensor) -> list[int]:
        """Rows whose diagonal entry is missing or <= 0."""
        d = torch.zeros(self.n, dtype=values.dtype, device=values.device)
        d[self.indices[0, self.diag]] = values[self.diag]
        return (d <= 0).nonzero()[:, 0].tolist()


class _SuperLU:
    def __init__(self, pattern: _Pattern, values: torch.Tensor):
        _count("analyses")
        _count("factorizations")
        A = pattern.csc(values)
        self._perm = _amd_order(pattern)
        try:
            if self._perm is None:
                self._lu = scipy.sparse.linalg.splu(A)
            else:  # the symmetric AMD permutation, kept as the column order (rows still pivot)
                self._lu = scipy.sparse.linalg.splu(A[self._perm][:, self._perm], permc_spec="NATURAL")
        except RuntimeError as e:  # "Factor is exactly singular"
            raise SolverError(f"SuperLU could not factor A: {e}") from None

    def __call__(self, B: torch.Tensor, transpose: bool) -> torch.Tensor:
        b, p = B.cpu().numpy(), self._perm
        trans = "T" if transpose else "N"
        if p is None:
            X = self._lu.solve(b, trans=trans)
        else:  # A[p][:, p] x[p] = b[p]
            X = np.empty_like(b)
            X[p] = self._lu.solve(np.ascontiguousarray(b[p]), trans=trans)
        return torch.from_numpy(X).to(device=B.device, dtype=B.dtype)


def _amd_order(pattern: _Pattern) -> np.ndarray | None:
    """CHOLMOD's AMD permutation of a structurally symmetric pattern, or ``None`` (not
    symmetric, or no scikit-sparse 0.4): the column order SuperLU then keeps. On mesh operators
    it factors about 2x faster than SuperLU's COLAMD (a 21,904-vertex grid: 0.055 s against
    0.098 s; a 38,943-vertex icosphere cap: 0.23 s against 0.38 s), where SuperLU's own minimum
    degree on ``A^T + A`` can be 50x slower."""
    cholmod = _cholmod()
    if not pattern.symmetric or cholmod is None or hasattr(cholmod, "CholeskyFactor"):
        return None
    if "amd" not in pattern.symbolic:
        ones = torch.ones(pattern.indices.shape[1], dtype=torch.float64)
        pattern.symbolic["amd"] = cholmod.analyze(pattern.csc(ones), mode="simplicial", ordering_method="amd").P()
    return pattern.symbolic["amd"]


class _Cholespy:
    _CUDA_MAX_RHS = 128  # cholespy's CUDA solve handles at most 128 right-hand sides per call

    def __init__(self, pattern: _Pattern, values: torch.Tensor):
        from cholespy import CholeskySolverD, CholeskySolverF, MatrixType

        cls = CholeskySolverD if values.dtype == torch.float64 else CholeskySolverF
        lower = pattern.indices[0] >= pattern.indices[1]  # cholespy reads the lower triangle only
        row, col = pattern.indices[:, lower].to(torch.int32)
        _count("analyses")
        _count("factorizations")
        try:
            self._solver = cls(pattern.n, row.contiguous(), col.contiguous(),
                               values[lower].contiguous(), MatrixType.COO)
        except ValueError as e:  # "Matrix is not positive definite!"
            raise _NotPositiveDefinite(str(e)) from None

    def __call__(self, B: torch.Tensor, transpose: bool) -> torch.Tensor:
        step = self._CUDA_MAX_RHS if B.is_cuda else max(B.shape[1], 1)
        X = torch.empty_like(B)
        for j in range(0, B.shape[1], step):
            b = B[:, j:j + step].contiguous()
            x = torch.empty_like(b)
            self._solver.solve(b, x)
            X[:, j:j + step] = x
        return X


class _Cholmod:
    def __init__(self, pattern: _Pattern, values: torch.Tensor, mode: str):
        cholmod = _cholmod()
        new_api = hasattr(cholmod, "CholeskyFactor")  # scikit-sparse >= 0.5
        S = pattern.csc(values.to(torch.float64), sparse_array=new_api)
        if new_api:  # its simplicial factor's kind (LL^T or LDL^T) is not checked here: keep LL^T
            mode = "supernodal"
        if mode not in pattern.symbolic:
            _count("analyses")
            # Supernodal factors are LL^T, which meets a non-positive pivot on an indefinite A
            # (as cholespy does); simplicial ones are LDL^T, checked below.
            pattern.symbolic[mode] = (cholmod.CholeskyFactor(S, supernodal_mode=mode) if new_api
                                      else cholmod.analyze(S, mode=mode, ordering_method=ORDERING[mode]))
        _count("factorizations")
        try:
            if new_api:
                self._factor = pattern.symbolic[mode].copy().factorize(S)
            else:
                self._factor = pattern.symbolic[mode].cholesky(S)
        except cholmod.CholmodNotPositiveDefiniteError as e:
            raise _NotPositiveDefinite(str(e)) from None
        if mode == "simplicial":
            d = self._factor.D()
            if not (d > 0).all():
                raise _NotPositiveDefinite(f"LDL^T pivot {float(d.min()):.3g} <= 0")
        self._solve = self._factor.solve if new_api else self._factor.solve_A

    def __call__(self, B: torch.Tensor, transpose: bool) -> torch.Tensor:
        X = self._solve(B.cpu().numpy().astype(np.float64))
        return torch.from_numpy(np.ascontiguousarray(X)).to(device=B.device, dtype=B.dtype)


class _Solve(torch.autograd.Function):
    """X = A^-1 B (or A^-T B); differentiable w.r.t. B and, for A^-1 B, A's values."""

    @staticmethod
    def forward(ctx, factor, transpose, values, B):
        # ``values`` is unused here: it is an input only so that its gradient is asked for.
        X = factor._apply(B, transpose)
        ctx.factor, ctx.transpose = factor, transpose
        ctx.save_for_backward(X)
        return X

    @staticmethod
    @once_differentiable
    def backward(ctx, G):
        (X,) = ctx.saved_tensors
        lam = ctx.factor._apply(G.contiguous(), not ctx.transpose)
        grad_values = None
        if ctx.needs_input_grad[2]:
            # x = A^-1 b  =>  dL/dA_ij = -lam_i x_j, lam = A^-T dL/dx; only at stored entries.
            row, col = ctx.factor._pattern.indices
            grad_values = -edge_dot(lam, X, row, col)
        return None, None, grad_values, lam if ctx.needs_input_grad[3] else None


class Factorization:
    """A factored square sparse matrix A (n, n), reusable for many right-hand sides.

    Made by :func:`factorize`. ``solve`` and ``solve_transpose`` are differentiable w.r.t. B
    (not w.r.t. A: use :func:`solve` for that).

    Attributes:
        backend: the backend that factored A (``"cholmod"``, ``"cholespy"`` or ``"superlu"``).
    """

    def __init__(self, backend: str, solver, pattern: _Pattern, values: torch.Tensor,
                 request: str):
        self.backend = backend
        self._solver = solver
        self._pattern = pattern
        self._values = values.clone()
        self._request = request

    @property
    def shape(self) -> tuple[int, int]:
        return (self._pattern.n, self._pattern.n)

    @property
    def dtype(self) -> torch.dtype:
        return self._values.dtype

    @property
    def device(self) -> torch.device:
        return self._values.device

    def __repr__(self) -> str:
        return f"Factorization(backend={self.backend!r}, shape={self.shape}, dtype={self.dtype})"

    def _matches(self, pattern: _Pattern, values: torch.Tensor, request: str) -> bool:
        return (self._pattern is pattern and self._request == request
                and self._values.dtype == values.dtype and torch.equal(self._values, values))

    def _apply(self, B: torch.Tensor, transpose: bool) -> torch.Tensor:
        X = self._solver(B.detach(), transpose)  # symmetric backends ignore transpose
        if not bool(torch.isfinite(X).all()):
            raise SolverError(f"the {self.backend} solve produced non-finite values: A is "
                              "numerically singular")
        return X

    def _solve(self, B: torch.Tensor, transpose: bool, values: torch.Tensor | None = None):
        check_dense(B, self.shape[0], self._values, "B")
        check_finite(B, "B")
        B2 = B.unsqueeze(1) if B.dim() == 1 else B
        X = _Solve.apply(self, transpose, values, B2)
        return X.squeeze(1) if B.dim() == 1 else X

    def solve(self, B: torch.Tensor) -> torch.Tensor:
        """A^-1 B for B (n,) or (n, k); same dtype and device as A."""
        return self._solve(B, False)

    def solve_transpose(self, B: torch.Tensor) -> torch.Tensor:
        """A^-T B for B (n,) or (n, k); same dtype and device as A."""
        return self._solve(B, True)


def _pattern(indices: torch.Tensor, n: int) -> _Pattern:
    with _lock:
        for i, p in enumerate(_patterns):
            if p.matches(indices, n):
                _patterns.append(_patterns.pop(i))
                return p
    p = _Pattern(indices, n)
    with _lock:
        _patterns.append(p)
        del _patterns[:max(len(_patterns) - CACHE_SIZE, 0)]
    return p


def _cholesky(backend: str, pattern: _Pattern, values: torch.Tensor, request: str, mode: str) -> Factorization:
    solver = _Cholmod(pattern, values, mode) if backend == "cholmod" else _Cholespy(pattern, values)
    return Factorization(backend, solver, pattern, values, request)


def _build(pattern: _Pattern, values: torch.Tensor, backend: str, mode: str, request: str) -> Factorization:
    if backend in ("cholmod", "cholespy"):
        if not pattern.symmetric_values(values):
            raise InputError(f"backend={backend!r} needs a symmetric matrix and A is not "
                             "symmetric; use backend='superlu' or 'auto'")
        rows = pattern.nonpositive_diagonal(values)
        if rows:
            raise SolverError(f"A is not positive definite: diagonal entries at rows "
                              f"{format_indices(rows)} are missing or <= 0 (backend={backend!r})")
        try:
            return _cholesky(backend, pattern, values, request, mode)
        except _NotPositiveDefinite as e:
            raise SolverError(f"A is not positive definite ({backend}: {e}); use "
                              "backend='superlu' or 'auto'") from None
    if backend == "auto" and pattern.symmetric_values(values) \
            and not pattern.nonpositive_diagonal(values):
        try:  # cholmod solves on the host: on a GPU, cholespy keeps the solves on the device
            chol = "cholmod" if cholmod_available() and values.device.type == "cpu" else "cholespy"
            return _cholesky(chol, pattern, values, request, mode)
        except _NotPositiveDefinite:
            pass  # symmetric but indefinite: LU below
    return Factorization("superlu", _SuperLU(pattern, values), pattern, values, request)


def _factorize(A: torch.Tensor, backend: str, mode: str = "supernodal") -> Factorization:
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    if backend == "cholmod" and not cholmod_available():
        raise InputError("backend='cholmod' needs scikit-sparse (import sksparse.cholmod failed)")
    if A.dtype not in (torch.float32, torch.float64):
        raise InputError(f"direct solves need float32 or float64, got {A.dtype}")
    if A.shape[0] == 0:
        raise InputError("A is empty (0 x 0)")
    values = A.values().detach()
    pattern = _pattern(A.indices(), A.shape[0])
    request = f"{backend}/{mode}"  # the cache key's backend part
    with _lock:
        for i, f in enumerate(_factors):
            if f._matches(pattern, values, request):
                _factors.append(_factors.pop(i))
                _stats["hits"] += 1
                return f
    f = _build(pattern, values, backend, mode, request)
    with _lock:
        _factors.append(f)
        del _factors[:max(len(_factors) - CACHE_SIZE, 0)]
    return f


def factorize(A: torch.Tensor, backend: str = "auto", mode: str = "supernodal") -> Factorization:
    """Factor a square sparse matrix, or fetch its factorization from the cache.

    Args:
        A: sparse COO (n, n), float32 or float64, finite.
        backend: ``"auto"``, ``"cholmod"``, ``"cholespy"`` or ``"superlu"`` (see module doc).
        mode: CHOLMOD's ``"supernodal"`` or ``"simplicial"`` factor (see module doc); the
            other backends ignore it.

    Raises:
        InputError: bad A, unknown or unavailable backend or mode, non-symmetric A for a Cholesky
            backend.
        SolverError: A not positive definite (Cholesky backends) or singular.
    """
    return _factorize(check_coo(A, square=True), backend, mode)


def solve(A: torch.Tensor, B: torch.Tensor, backend: str = "auto") -> torch.Tensor:
    """Solve A X = B with a sparse direct factorization, differentiable w.r.t. A's values and B.

    Args:
        A: sparse COO (n, n) (coalesced first if it is not); float32 or float64, finite.
        B: dense (n,) or (n, k), same dtype and device as A.
        backend: ``"auto"``, ``"cholmod"``, ``"cholespy"`` or ``"superlu"`` (see module doc).

    Returns:
        X shaped like B, on B's device (see the module doc for the host copies of each backend;
        :func:`~torchsurf.linalg.cg` is the all-device alternative).

    Gradients: with lam = A^-T G, ``grad_B = lam`` and
    ``grad_values = -(lam[row] * X[col]).sum(-1)`` (one number per stored entry, flowing back
    through ``A.values()``). The factorization is cached, so the backward pass and repeated
    solves with the same A do not refactor.
    """
    A = check_coo(A, square=True)
    return _factorize(A, backend)._solve(B, False, A.values())


def cache_info() -> dict:
    """Counters since the last :func:`clear_cache`: ``hits`` (factorizations served from the
    cache), ``factorizations`` (numeric factorizations run, failed Cholesky attempts included),
    ``analyses`` (symbolic analyses run; cholespy and SuperLU do one per factorization),
    and the current ``size`` (cached factorizations) and ``patterns``."""
    with _lock:
        return {**_stats, "size": len(_factors), "patterns": len(_patterns)}


def clear_cache() -> None:
    """Drop every cached factorization and symbolic analysis and reset the counters."""
    with _lock:
        _factors.clear()
        _patterns.clear()
        for key in _stats:
            _stats[key] = 0


# Free the native factors before interpreter teardown (nanobind reports them as leaks otherwise).
atexit.register(clear_cache)
