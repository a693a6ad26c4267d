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
    """Ruge-Stuben AMG hierarchy of ``A D_s`` and preconditioned BiCGStab solves (module doc).

    Args:
        A: scipy sparse ``(n, n)`` float64.
        scale: ``(n,)`` positive near-null vector ``s`` of ``A`` (``None``: ones).
        rtol: relative residual ``||b - A x|| / ||b||`` at which a solve stops.
        maxiter: BiCGStab iteration limit (each iteration applies two V-cycles).
    """

    def __init__(self, A, scale: np.ndarray | None = None, rtol: float = 1e-12, maxiter: int = 200):
        pyamg = _pyamg()
        if pyamg is None:
            raise InputError("the AMG backend needs pyamg (pip install pyamg)")
        n = A.shape[0]
        self._scale = np.ones(n) if scale is None else np.asarray(scale, dtype=np.float64)
        if self._scale.shape != (n,) or not (self._scale > 0).all():
            raise InputError(f"scale must be a positive ({n},) vector")
        self._A = scipy.sparse.csr_matrix(A @ scipy.sparse.diags(self._scale))
        cycle = pyamg.ruge_stuben_solver(self._A.astype(np.float32), max_coarse=500).aspreconditioner(cycle="V")
        self._cycle = scipy.sparse.linalg.LinearOperator(
            A.shape, lambda r: cycle.matvec(r.astype(np.float32)).astype(np.float64), dtype=np.float64)
        self.rtol, self.maxiter = float(rtol), int(maxiter)

    def solve(self, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """``A^-1 b`` for ``b (n,)``, from the guess ``x0 (n,)`` (default ``b``)."""
        y0 = (b if x0 is None else x0) / self._scale
        y, info = scipy.sparse.linalg.bicgstab(self._A, b, x0=y0, rtol=self.rtol, atol=0.0, M=self._cycle,
                                               maxiter=self.maxiter)
        if info != 0:
            raise SolverError(f"AMG-BiCGStab did not reach rtol {self.rtol:g} in {self.maxiter} iterations"
                              if info > 0 else f"AMG-BiCGStab broke down (scipy info {info})")
        return y * self._scale
