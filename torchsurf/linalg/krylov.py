"""Batched Krylov solvers: conjugate gradients and BiCGStab for many right-hand sides at once.

Pure torch, on whatever device the operands live. Every column of B (n, k) runs its own
recurrence with its own step sizes; a column that has converged is frozen (zero steps) while
the others go on, so each column ends where a one-column solve would have stopped. Column j
stops when its residual satisfies ||b_j - A x_j|| <= max(rtol ||b_j||, atol). The solvers are
not differentiable (inputs are detached); use :func:`torchsurf.linalg.solve` for gradients.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from ..errors import InputError, NonFiniteError, SolverError, format_indices
from .segments import Segments
from .sparse import SparseMatrix, check_dense, check_finite, csr_mm

Operator = Callable[[torch.Tensor], torch.Tensor]


@dataclass
class KrylovResult:
    """Outcome of :func:`cg` or :func:`bicgstab`.

    Attributes:
        solution: (n, k), or (n,) for a vector right-hand side.
        iterations: (k,) int64, iterations each column ran (0-dim for a vector right-hand side).
        residuals: (k,) final relative residuals ||b - A x|| / ||b||, recomputed from the
            solution (absolute where b = 0).
        converged: (k,) bool, whether the column met its tolerance within ``maxiter``.
    """

    solution: torch.Tensor
    iterations: torch.Tensor
    residuals: torch.Tensor
    converged: torch.Tensor


def _dot(U: torch.Tensor, V: torch.Tensor) -> torch.Tensor:
    return (U * V).sum(0)


def _norm(U: torch.Tensor) -> torch.Tensor:
    return _dot(U, U).sqrt()  # vector_norm is ~10x slower on column-major blocks


def _work(T: torch.Tensor) -> torch.Tensor:
    """T (n, k) in the working layout: column-major on the CPU, where the per-column reductions
    and broadcasts run on contiguous memory (and SparseMatrix keeps that layout); row-major
    elsewhere (one sparse-times-dense kernel for all columns). Copies only if needed."""
    return T.t().contiguous().t() if T.device.type == "cpu" else T.contiguous()


def _checked(fn: Operator, what: str) -> Operator:
    """Wrap a user callable so a wrong output shape or dtype is reported, not broadcast."""
    def apply(X: torch.Tensor) -> torch.Tensor:
        Y = fn(X)
        if not isinstance(Y, torch.Tensor) or Y.shape != X.shape or Y.dtype != X.dtype:
            got = f"{tuple(Y.shape)} {Y.dtype}" if isinstance(Y, torch.Tensor) else type(Y).__name__
            raise InputError(f"{what} returned {got} for an input of {tuple(X.shape)} {X.dtype}")
        return Y
    return apply


def _operator(A) -> tuple[Operator, SparseMatrix | None]:
    if isinstance(A, torch.Tensor) and A.layout == torch.sparse_coo:
        A = SparseMatrix.from_coo(A)
    elif isinstance(A, torch.Tensor) and A.layout == torch.sparse_csr:
        A = SparseMatrix.from_csr(A)
    if isinstance(A, SparseMatrix):
        if A.shape[0] != A.shape[1]:
            raise InputError(f"A must be square, got shape {tuple(A.shape)}")
        csr = A.csr
        return lambda X: csr_mm(csr, X), A  # the solvers' operands are detached: no autograd node
    if isinstance(A, torch.Tensor):
        raise InputError(f"A must be a sparse matrix, a SparseMatrix or a callable, got a "
                         f"{A.layout} tensor (wrap a dense matrix as lambda X: A @ X)")
    if callable(A):
        return _checked(A, "A"), None
    raise InputError(f"A must be a sparse matrix, a SparseMatrix or a callable, "
                     f"got {type(A).__name__}")


def _preconditioner(preconditioner, matrix: SparseMatrix | None, spd: bool) -> Operator:
    if preconditioner is None:
        return lambda R: R
    if isinstance(preconditioner, str) and preconditioner == "jacobi":
        if matrix is None:
            raise InputError("preconditioner='jacobi' needs the diagonal of A, which is a callable "
                             "here; pass preconditioner=None or a callable R -> M^-1 R")
        d = matrix.diagonal()
        if spd and bool((d <= 0).any()):
            rows = (d <= 0).nonzero()[:, 0].tolist()
            raise SolverError(f"A has non-positive diagonal entries at rows "
                              f"{format_indices(rows)}: it is not symmetric positive definite, "
                              "as cg needs")
        if bool((d == 0).any()):
            rows = (d == 0).nonzero()[:, 0].tolist()
            raise InputError(f"A has zero diagonal entries at rows {format_indices(rows)}: Jacobi "
                             "preconditioning is undefined; pass preconditioner=None")
        inv = d.reciprocal().unsqueeze(1)
        return lambda R: R * inv
    if callable(preconditioner) and not isinstance(preconditioner, str):
        return _checked(preconditioner, "preconditioner")
    raise InputError(f"preconditioner must be 'jacobi', None or a callable, got {preconditioner!r}")


@dataclass
class _Problem:
    """Validated operands of a solve, in (n, k) working form."""

    op: Operator
    M: Operator
    B: torch.Tensor
    X: torch.Tensor
    bnorm: torch.Tensor
    tol: torch.Tensor
    maxiter: int
    vector: bool


def _setup(A, B, x0, rtol, atol, maxiter, preconditioner, spd: bool) -> _Problem:
    op, matrix = _operator(A)
    if not isinstance(B, torch.Tensor):
        raise InputError(f"B must be a torch.Tensor, got {type(B).__name__}")
    if not B.dtype.is_floating_point:
        raise InputError(f"B must have a floating-point dtype, got {B.dtype}")
    n = matrix.shape[0] if matrix is not None else (B.shape[0] if B.dim() else 0)
    check_dense(B, n, matrix._csr if matrix is not None else B, "B")
    check_finite(B, "B")
    vector = B.dim() == 1
    B2 = _work((B.unsqueeze(1) if vector else B).detach())
    if x0 is None:
        X = torch.zeros_like(B2)
    else:
        check_dense(x0, n, B, "x0")
        if x0.shape != B.shape:
            raise InputError(f"x0 must have the shape of B {tuple(B.shape)}, got {tuple(x0.shape)}")
        check_finite(x0, "x0")
        X = x0.detach().reshape(B2.shape)
    for name, v in (("rtol", rtol), ("atol", atol)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < float("inf"):
            raise InputError(f"{name} must be a finite number >= 0, got {v!r}")
    if maxiter is None:
        maxiter = 10 * n
    if isinstance(maxiter, bool) or not isinstance(maxiter, int) or maxiter < 0:
        raise InputError(f"maxiter must be an int >= 0, got {maxiter!r}")
    M = _preconditioner(preconditioner, matrix, spd)
    bnorm = _norm(B2)
    X = _work(torch.where(bnorm > 0, X, 0.0))  # b = 0 has the exact solution 0
    tol = torch.clamp(rtol * bnorm, min=atol)
    return _Problem(op, M, B2, X, bnorm, tol, maxiter, vector)


def _raise_nonfinite(name: str, it: int, nonfinite: torch.Tensor) -> None:
    cols = nonfinite.nonzero()[:, 0].tolist()
    raise NonFiniteError(it, f"{name} produced non-finite values in columns {format_indices(cols)}")


def _finish(name: str, pb: _Problem, X, iters, active, raise_on_fail: bool) -> KrylovResult:
    B, bnorm = pb.B, pb.bnorm
    rnorm = _norm(B - pb.op(X))
    residuals = torch.where(bnorm > 0, rnorm / bnorm.clamp(min=torch.finfo(B.dtype).tiny), rnorm)
    converged = ~active
    if raise_on_fail and not bool(converged.all()):
        cols = active.nonzero()[:, 0].tolist()
        res = ", ".join(f"{r:.2e}" for r in residuals[active][:10].tolist())
        raise SolverError(f"{name} did not converge within maxiter={pb.maxiter} iterations for "
                          f"columns {format_indices(cols)} (relative residuals {res}); raise "
                          "maxiter or rtol, or pass raise_on_fail=False to get the iterate")
    if pb.vector:
        return KrylovResult(X[:, 0], iters[0], residuals[0], converged[0])
    return KrylovResult(X.contiguous(), iters, residuals, converged)


def cg(A, B: torch.Tensor, x0: torch.Tensor | None = None, rtol: float = 1e-10,
       atol: float = 0.0, maxiter: int | None = None, preconditioner="jacobi",
       raise_on_fail: bool = True, groups: torch.Tensor | None = None) -> KrylovResult:
    """Preconditioned conjugate gradients for a symmetric positive definite A, batched over columns.

    With ``groups``, A must be block diagonal over the row groups (e.g. the meshes of a packed
    batch) and every (group, column) pair runs its own recurrence: the result equals separate
    solves of each block, up to rounding.

    Args:
        A: (n, n) SPD matrix: torch sparse COO/CSR tensor, :class:`SparseMatrix`, or a callable
            mapping an (n, k) block to A @ block (k = 1 for a vector B; on the CPU the block is
            column-major, i.e. not contiguous).
        B: right-hand sides (n, k), or (n,).
        x0: initial guess shaped like B (zeros when ``None``).
        rtol, atol: column j stops when ||r_j|| <= max(rtol ||b_j||, atol).
        maxiter: iteration limit (default 10 n).
        preconditioner: ``"jacobi"`` (inverse diagonal of A; needs an explicit matrix), ``None``,
            or a callable R -> M^-1 R on (n, k) blocks (M SPD).
        raise_on_fail: raise :class:`SolverError` when a column misses its tolerance.
        groups: optional (n,) long block index of every row, in ``[0, G)``, or the
            :class:`~torchsurf.linalg.segments.Segments` of contiguous blocks (sorted groups
            become that: sums bit-identical to each block's alone); the tolerances and the result's per-column fields then hold per
            (group, column): ``iterations``, ``residuals`` and ``converged`` are (G, k).

    Returns:
        :class:`KrylovResult`.

    Raises:
        SolverError: p^T A p <= 0 (A not SPD) or r^T M^-1 r <= 0 (preconditioner not SPD), or
            no convergence within ``maxiter``.
        NonFiniteError: an iterate turned NaN or infinite (carries the iteration).
    """
    pb = _setup(A, B, x0, rtol, atol, maxiter, preconditioner, spd=True)
    dot, expand = _reductions(pb, groups)
    op, M, X = pb.op, pb.M, pb.X
    bnorm = dot(pb.B, pb.B).sqrt()
    tol = torch.clamp(rtol * bnorm, min=atol)
    R = pb.B.clone() if x0 is None else pb.B - op(X)
    active = dot(R, R).sqrt() > tol
    iters = torch.zeros_like(active, dtype=torch.int64)
    it, any_active = 0, bool(active.any())
    if any_active:
        Z = M(R)
        P = Z.clone()
        rz = dot(R, Z)
    while any_active and it < pb.maxiter:
        it += 1
        AP = op(P)
        pAp = dot(P, AP)
        alpha = expand(torch.where(active, rz / pAp, 0.0))  # frozen columns take zero steps
        X.addcmul_(P, alpha)
        R.addcmul_(AP, alpha, value=-1)
        rnorm = dot(R, R).sqrt()
        iters += active
        curvature = active & (pAp <= 0)
        active = active & (rnorm > tol)
        nonfinite = ~torch.isfinite(rnorm)
        bad_curvature, bad_value, any_active = torch.stack(
            [curvature.any(), nonfinite.any(), active.any()]).tolist()  # host sync
        if bad_curvature:
            cols = curvature.nonzero()[:, -1].tolist()
            raise SolverError(f"cg broke down at iteration {it}: p^T A p <= 0 in columns "
                              f"{format_indices(cols)}, so A is not symmetric positive definite")
        if bad_value:
            _raise_nonfinite("cg", it, nonfinite.reshape(-1, nonfinite.shape[-1]).any(0))
        if not any_active:
            break  # converged: no preconditioner application for a direction never taken
        Z = M(R)
        rz_new = dot(R, Z)
        m_indefinite = active & (rz_new <= 0)
        nonfinite = ~torch.isfinite(rz_new)
        bad_value, bad_m = torch.stack([nonfinite.any(), m_indefinite.any()]).tolist()
        if bad_value:
            _raise_nonfinite("cg", it, nonfinite.reshape(-1, nonfinite.shape[-1]).any(0))
        if bad_m:
            cols = m_indefinite.nonzero()[:, -1].tolist()
            raise SolverError(f"cg broke down at iteration {it}: r^T M^-1 r <= 0 in columns "
                              f"{format_indices(cols)}, so the preconditioner is not SPD")
        beta = expand(torch.where(active, rz_new / rz, 0.0))
        P.mul_(beta).add_(Z)
        rz = rz_new
    if groups is None:
        return _finish("cg", pb, X, iters, active, raise_on_fail)
    E = pb.B - op(X)
    rnorm = dot(E, E).sqrt()
    residuals = torch.where(bnorm > 0, rnorm / bnorm.clamp(min=torch.finfo(rnorm.dtype).tiny), rnorm)
    if raise_on_fail and bool(active.any()):
        raise SolverError(f"cg did not converge within maxiter={pb.maxiter} iterations for "
                          f"{int(active.sum())} (group, column) pairs; raise maxiter or rtol")
    return KrylovResult(X[:, 0] if pb.vector else X.contiguous(), iters, residuals, ~active)


def _reductions(pb: _Problem, groups):
    """``(dot, expand)``: per-column inner products of (n, k) blocks -- (k,), or (G, k) segment
    sums over the row ``groups`` -- and the map of those scalars back onto the rows."""
    if groups is None:
        return _dot, lambda s: s
    if not isinstance(groups, Segments):
        if not isinstance(groups, torch.Tensor) or groups.shape != (pb.B.shape[0],) or groups.dtype != torch.long:
            raise InputError(f"groups must be a ({pb.B.shape[0]},) long tensor or Segments")
        groups = groups.to(pb.B.device)
        if groups.numel() and bool((groups[1:] < groups[:-1]).any()):
            n_groups = int(groups.max()) + 1

            def dot(U, V):
                return U.new_zeros(n_groups, U.shape[1]).index_add_(0, groups, U * V)

            return dot, lambda s: s[groups]
        groups = Segments(torch.bincount(groups))  # sorted, as just checked: contiguous blocks
    if groups.n_rows != pb.B.shape[0]:
        raise InputError(f"groups cover {groups.n_rows} rows, B has {pb.B.shape[0]}")
    # the same sums for a block alone and in a batch (Segments.sum); one group's scalars broadcast
    return lambda U, V: groups.sum(U * V), (lambda s: s) if groups.n_items == 1 else groups.expand


def bicgstab(A, B: torch.Tensor, x0: torch.Tensor | None = None, rtol: float = 1e-10,
             atol: float = 0.0, maxiter: int | None = None, preconditioner="jacobi",
             raise_on_fail: bool = True) -> KrylovResult:
    """Right-preconditioned BiCGStab for a general (non-symmetric) A, batched over columns.

    Same arguments and result as :func:`cg`; the Jacobi preconditioner needs a nonzero diagonal
    and a callable preconditioner may be any approximate inverse. Each iteration costs two
    products with A; a column whose half-step residual s already meets the tolerance stops there.

    Raises:
        SolverError: breakdown (the shadow residual became orthogonal to r or to A p, or A s
            became orthogonal to s: restart from another ``x0`` or use a direct solve), or no
            convergence within ``maxiter``.
        NonFiniteError: an iterate turned NaN or infinite (carries the iteration).
    """
    pb = _setup(A, B, x0, rtol, atol, maxiter, preconditioner, spd=False)
    op, M, X, tol = pb.op, pb.M, pb.X, pb.tol
    eps = torch.finfo(X.dtype).eps
    R = pb.B.clone() if x0 is None else pb.B - op(X)
    R_hat = R.clone()
    r_hat_norm = _norm(R_hat)
    P, V = torch.zeros_like(R), torch.zeros_like(R)
    rho_prev = alpha = omega = torch.ones_like(r_hat_norm)
    rnorm = _norm(R)
    active = rnorm > tol
    iters = torch.zeros_like(active, dtype=torch.int64)
    it, any_active = 0, bool(active.any())
    while any_active and it < pb.maxiter:
        it += 1
        rho = _dot(R_hat, R)
        beta = torch.where(active, (rho / rho_prev) * (alpha / omega), 0.0)
        P = R + beta * (P - omega * V)
        P_hat = M(P)
        V = op(P_hat)
        rv = _dot(R_hat, V)
        alpha = torch.where(active, rho / rv, 0.0)
        S = R - alpha * V
        snorm = _norm(S)
        full = active & (snorm > tol)  # the others converge at the half step
        S_hat = M(S)
        T = op(S_hat)
        ts, tt = _dot(T, S), _dot(T, T)
        omega = torch.where(full, ts / tt, 0.0)
        X.addcmul_(P_hat, alpha).addcmul_(S_hat, omega)
        R = S - omega * T
        # Breakdown: a cosine that should be O(1) has collapsed to rounding level.
        breakdown = (active & ((rho.abs() <= eps * r_hat_norm * rnorm)
                               | (rv.abs() <= eps * r_hat_norm * _norm(V))))
        breakdown |= full & (ts.abs() <= eps * tt.sqrt() * snorm)
        rnorm = _norm(R)
        iters += active
        active = active & (rnorm > tol)
        nonfinite = ~torch.isfinite(rnorm)
        flags = torch.stack([breakdown.any(), nonfinite.any(), active.any()])
        bad_breakdown, bad_value, any_active = flags.tolist()  # one host sync per iteration
        if bad_breakdown:
            cols = breakdown.nonzero()[:, 0].tolist()
            raise SolverError(f"bicgstab broke down at iteration {it} in columns "
                              f"{format_indices(cols)}; restart from another x0 or use a direct "
                              "solve")
        if bad_value:
            _raise_nonfinite("bicgstab", it, nonfinite)
        # Keep the frozen columns' scalars at 1 so the next beta stays finite.
        rho_prev = torch.where(active, rho, 1.0)
        alpha = torch.where(active, alpha, 1.0)
        omega = torch.where(active, omega, 1.0)
    return _finish("bicgstab", pb, X, iters, active, raise_on_fail)
