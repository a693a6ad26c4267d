"""Sparse LU by Intel MKL PARDISO (optional extra ``solvers``: pypardiso, which brings MKL; CPU).

PARDISO orders by METIS nested dissection, which on a 2-D grid fills less than SuperLU's
minimum degree and builds dense supernodes, and factors them with BLAS-3 on MKL's threads. A
matrix whose diagonal spreads over more than :data:`REFINE_SPREAD` (``max |a_ii| / min |a_ii|``)
gets its solves refined with extended-precision residuals (``iparm[8] = -REFINEMENT``). One
:class:`PardisoLU` keeps one symbolic analysis (ordering, supernodes) of a sparsity pattern and up
to ``factors`` numeric factorizations of matrices with that pattern. The matrix type is "real,
structurally symmetric" (``mtype = 1``: diagonal pivots, perturbed below 1e-13 relative, which a
diagonally dominant matrix never needs), so the pattern must hold ``(j, i)`` with every ``(i, j)``
and every diagonal entry. pypardiso is used to find and load MKL's runtime; the calls are made here
(zero-based indices, several factors per analysis, which pypardiso's solver does not offer).
"""

from __future__ import annotations

import ctypes
import functools
import weakref

import numpy as np
import scipy.sparse

from ..errors import InputError, SolverError

#: refinement steps per solve of a widely spread matrix. Relative errors of the unrefined solve
#: against an extended-precision reference on osmosis steps grow with the diagonal's spread:
#: 1e-14 at 6e3, 1e-12 at 6e6, 5e-10 at 6e8, 2e-7 at 5e10 (non-linear osmosis, eps = 1e-7); one
#: step still leaves 1e-7 there, two reach 3e-12
REFINEMENT = 2
#: diagonal spread from which solves are refined
REFINE_SPREAD = 1e6
#: iparm entries (1-based, as in MKL's documentation) set besides the refinement: user values,
#: METIS ordering, pivot perturbation 1e-13, no scaling or matching, zero-based indices
_IPARM = {1: 1, 2: 2, 10: 13, 11: 0, 13: 0, 35: 1}
_INT, _P = ctypes.c_int32, ctypes.c_void_p


@functools.cache
def _mkl():
    """MKL's runtime library with ``pardiso`` bound, or ``None`` when pypardiso or MKL is missing."""
    try:
        import pypardiso

        lib = pypardiso.PyPardisoSolver().libmkl  # raises ImportError when libmkl_rt is missing
    except (ImportError, OSError):
        return None
    lib.pardiso.argtypes = [_P, ctypes.POINTER(_INT), ctypes.POINTER(_INT), ctypes.POINTER(_INT),
                            ctypes.POINTER(_INT), ctypes.POINTER(_INT), _P, _P, _P, _P,
                            ctypes.POINTER(_INT), _P, ctypes.POINTER(_INT), _P, _P, ctypes.POINTER(_INT)]
    lib.pardiso.restype = None
    lib.MKL_Set_Num_Threads_Local.restype = ctypes.c_int
    return lib


def pardiso_available() -> bool:
    """Whether pypardiso and its MKL runtime load."""
    return _mkl() is not None


def _call(lib, pt, maxfct, mnum, phase, n, data, indptr, indices, iparm, b, x, threads) -> int:
    """One ``pardiso`` call on MKL's ``threads``; returns PARDISO's error code."""
    error = _INT(0)
    before = lib.MKL_Set_Num_Threads_Local(ctypes.c_int(threads))
    try:
        lib.pardiso(pt.ctypes.data, _INT(maxfct), _INT(mnum), _INT(1), _INT(phase), _INT(n),
                    _ptr(data), _ptr(indptr), _ptr(indices), None, _INT(1), iparm.ctypes.data, _INT(0),
                    _ptr(b), _ptr(x), ctypes.byref(error))
    finally:
        lib.MKL_Set_Num_Threads_Local(ctypes.c_int(before))
    return error.value


def _ptr(a: np.ndarray | None):
    return None if a is None else a.ctypes.data


class PardisoLU:
    """PARDISO LU of real structurally symmetric matrices sharing one pattern (module doc).

    Args:
        A: scipy CSR ``(n, n)`` float64 with sorted indices and every diagonal entry stored: its
            pattern is analysed and its values become factor 0.
        factors: how many factorizations of the pattern are kept at once (slots ``0 ... factors-1``).
        threads: MKL threads.
    """

    def __init__(self, A: scipy.sparse.csr_matrix, factors: int = 1, threads: int = 1):
        lib = _mkl()
        if lib is None:
            raise InputError("the PARDISO backend needs pypardiso and MKL (pip install pypardiso)")
        if A.shape[0] != A.shape[1] or A.dtype != np.float64 or not A.has_sorted_indices:
            raise InputError(f"PARDISO needs a square float64 CSR with sorted indices, got {A.shape} {A.dtype}")
        self.n, self.factors, self._threads = A.shape[0], max(int(factors), 1), max(int(threads), 1)
        self._indptr, self._indices = A.indptr.astype(np.int32), A.indices.astype(np.int32)
        self._pt = np.zeros(64, dtype=np.int64)  # PARDISO's opaque handle
        self._iparm = np.zeros(64, dtype=np.int32)
        for i, value in _IPARM.items():
            self._iparm[i - 1] = value
        self._data: list[np.ndarray | None] = [None] * self.factors  # PARDISO reads A again in solves
        self._refine = [0] * self.factors
        rows = np.repeat(np.arange(self.n), np.diff(self._indptr))
        self._diagonal = np.flatnonzero(rows == self._indices)
        if self._diagonal.size != self.n:
            raise InputError(f"PARDISO needs every diagonal entry stored ({self._diagonal.size} of {self.n} are)")
        self._run(11, 1, A.data)
        weakref.finalize(self, _call, lib, self._pt, self.factors, 1, -1, 0, None, None, None, self._iparm,
                         None, None, 1)  # phase -1 frees every factor and the analysis
        self.refactor(A.data, 0)

    def _run(self, phase: int, slot: int, data, b=None, x=None) -> None:
        error = _call(_mkl(), self._pt, self.factors, slot, phase, self.n, data, self._indptr, self._indices,
                      self._iparm, b, x, self._threads)
        if error:
            raise SolverError(f"PARDISO phase {phase} failed with error {error}")

    def refactor(self, data: np.ndarray, slot: int = 0) -> None:
        """Factor the matrix with the analysed pattern and values ``data (nnz,)`` into ``slot``."""
        if not 0 <= slot < self.factors or data.shape != self._indices.shape:
            raise InputError(f"slot must lie in [0, {self.factors}) and data be ({self._indices.size},)")
        self._data[slot] = np.ascontiguousarray(data, dtype=np.float64)
        d = np.abs(self._data[slot][self._diagonal])
        self._refine[slot] = REFINEMENT if d.size and d.max() > REFINE_SPREAD * d.min() else 0
        self._run(22, slot + 1, self._data[slot])

    def solve(self, b: np.ndarray, slot: int = 0) -> np.ndarray:
        """``A^-1 b`` for ``b (n,)`` with the factor in ``slot``."""
        if not 0 <= slot < self.factors or self._data[slot] is None:
            raise InputError(f"factor slot {slot} holds no factorization")
        b = np.ascontiguousarray(b, dtype=np.float64)
        if b.shape != (self.n,):
            raise InputError(f"b must be ({self.n},), got {b.shape}")
        x = np.empty_like(b)
        self._iparm[7] = -self._refine[slot]
        self._run(33, slot + 1, self._data[slot], b, x)
        return x
