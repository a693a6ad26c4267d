"""BiCGStab preconditioned by classical algebraic multigrid (pyamg, optional extra ``solvers``;
CPU only).

For an M-matrix whose near-null vector ``s > 0`` is known (``A s ~ 0``), the system is solved
as ``(A D_s) y = b``, ``x = D_s y``: Ruge-Stuben interpolation reproduces constants, and
``A D_s`` has the constant as its near-null vector. The hierarchy costs a few times the matrix
(operator complexity about 2.2 on a 5-point grid) against a direct factor's ``O(n log n)`` fill,
and a solve a few V-cycles, so memory and time grow about linearly with ``n``. Converges well on
moderately scaled diffusion-drift systems (the linear osmosis step ``I - tau A`` with
``tau c ~ 1e3``); it stalls where the coefficients span many decades (non-linear osmosis with
``g ~ 1 / (|s| + 1e-7)``), which is for a direct solver. The hierarchy and its V-cycles are
single precision (a third less memory, a quarter less time); BiCGStab's products and residuals
are double, so the answer is as accurate as with a double hierarchy, in as many iterations.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from ..errors import InputError, SolverError


@functools.cache
def _pyamg():
    """The ``pyamg`` module, or ``None`` when it is not installed."""
    try:
        import pyamg
    except ImportError:
        return None
    return pyamg


def amg_available() -> bool:
    """Whether pyamg can be imported."""
    return _pyamg() is not None


class AMGSolver:
    """Ruge-Stuben AMG-preconditioned BiCGStab for one matrix, or several of one sparsity pattern
    (the channels of an image), sharing one hierarchy (module doc).

    The hierarchy (interpolation and coarse levels) is built once, on the mean of the scaled
    matrices ``A_k D_{s_k}``; each matrix keeps its own finest level (the smoother's matrix, in
    single precision, and BiCGStab's, in double). On the channels of an osmosis step this takes
    about the iterations of a hierarchy per channel, with one set-up and one set of coarse levels
    (docs/osmosis-megapixel.md).

    Args:
        matrices: a scipy sparse ``(n, n)`` float64, a sequence of them with one sparsity pattern, or
            a function ``k -> matrix k`` for ``k < len(scales)``. Each is read twice, for the mean
            and for its own values, so a function lets each matrix go before the next is made: the
            set-up holds only the mean.
        scales: ``(n,)`` positive near-null vector ``s`` of the matrix (``None``: ones), or one per
            matrix.
        rtol: relative residual ``||b - A x|| / ||b||`` at which a solve stops.
        maxiter: BiCGStab iteration limit (each iteration applies two V-cycles).
    """

    def __init__(self, matrices, scales=None, rtol: float = 1e-12, maxiter: int = 200):
        pyamg = _pyamg()
        if pyamg is None:
            raise InputError("the AMG backend needs pyamg (pip install pyamg)")
        if scipy.sparse.issparse(matrices):
            matrices, scales = [matrices], [scales]
        elif not callable(matrices):
            matrices = list(matrices)
            scales = [None] * len(matrices) if scales is None else list(scales)
            if len(scales) != len(matrices):
                raise InputError(f"{len(matrices)} matrices need as many scales, got {len(scales)}")
        elif scales is None:
            raise InputError("matrices given as a function need their scales, one per matrix")
        get = matrices if callable(matrices) else matrices.__getitem__
        if not len(scales):
            raise InputError("AMGSolver needs at least one matrix")
        self._indices = self._indptr = self._scale = None
        mean = None
        for k in range(len(scales)):
            data = self._scaled_values(get(k), scales, k)
            if mean is None:
                mean = data.astype(np.float32)
            else:
                np.add(mean, data, out=mean, casting="unsafe")
            del data
        mean /= len(scales)
        shape = (self._indptr.size - 1,) * 2
        self._ml = pyamg.ruge_stuben_solver(scipy.sparse.csr_matrix((mean, self._indices, self._indptr), shape=shape),
                                            max_coarse=500)
        del mean
        self._ml.levels[0].A = None  # the mean's values were for the set-up only
        for level in self._ml.levels[:-1]:  # restriction by a transposed view of P, not pyamg's second copy
            level.R, level.splitting = level.P.T, None
        self._A, self._fine = [], []  # BiCGStab's matrices (double), the smoother's (single)
        for k in range(len(scales)):
            data = self._scaled_values(get(k), scales, k)
            self._fine.append(scipy.sparse.csr_matrix((data.astype(np.float32), self._indices, self._indptr),
                                                      shape=shape))
            self._A.append(scipy.sparse.csr_matrix((data, self._indices, self._indptr), shape=shape))
        self.rtol, self.maxiter = float(rtol), int(maxiter)

    def _scaled_values(self, A, scales, k: int) -> np.ndarray:
        """The values of ``A D_s`` of matrix ``k`` on the index arrays of matrix 0 (shared: e.g. the
        grid's pattern, one copy for every channel); checks the pattern and the scales."""
        A = scipy.sparse.csr_matrix(A)  # no copy of a CSR
        if self._indices is None:
            self._indices, self._indptr = A.indices, A.indptr
            n = A.shape[0]
            self._scale = [np.ones(n) if s is None else np.asarray(s, dtype=np.float64) for s in scales]
            if any(s.shape != (n,) or not (s > 0).all() for s in self._scale):
                raise InputError(f"scale must be a positive ({n},) vector")
        elif not (np.array_equal(A.indptr, self._indptr) and np.array_equal(A.indices, self._indices)):
            raise InputError(f"matrix {k} does not have the sparsity pattern of matrix 0")
        data = self._scale[k][self._indices]
        data *= A.data
        return data

    def _vcycle(self, level: int, A, x: np.ndarray, b: np.ndarray) -> None:
        """One V-cycle on ``A x = b`` from ``level`` down, ``x`` updated in place (pyamg's cycle
        without the two residual norms per cycle its ``aspreconditioner`` takes: 2 of about 13
        products with the finest matrix)."""
        levels = self._ml.levels
        if level == len(levels) - 1:
            x[:] = self._ml.coarse_solver(A, b)
            return
        here = levels[level]
        here.presmoother(A, x, b)
        coarse_b = here.R @ (b - A @ x)
        coarse_x = np.zeros_like(coarse_b)
        self._vcycle(level + 1, levels[level + 1].A, coarse_x, coarse_b)
        x += here.P @ coarse_x
        here.postsmoother(A, x, b)

    def solve(self, b: np.ndarray, x0: np.ndarray | None = None, k: int = 0) -> np.ndarray:
        """``A_k^-1 b`` for ``b (n,)``, from the guess ``x0 (n,)`` (default ``b``)."""
        if not 0 <= k < len(self._A):
            raise InputError(f"matrix {k} is not one of the {len(self._A)} given")
        A, fine, scale = self._A[k], self._fine[k], self._scale[k]

        def precondition(r: np.ndarray) -> np.ndarray:
            x = np.zeros(r.shape, dtype=np.float32)
            self._vcycle(0, fine, x, r.astype(np.float32))
            return x.astype(np.float64)

        cycle = scipy.sparse.linalg.LinearOperator(A.shape, precondition, dtype=np.float64)
        y0 = (b if x0 is None else x0) / scale
        y, info = scipy.sparse.linalg.bicgstab(A, b, x0=y0, rtol=self.rtol, atol=0.0, M=cycle, maxiter=self.maxiter)
        if info != 0:
            raise SolverError(f"AMG-BiCGStab did not reach rtol {self.rtol:g} in {self.maxiter} iterations"
                              if info > 0 else f"AMG-BiCGStab broke down (scipy info {info})")
        return y * scale
