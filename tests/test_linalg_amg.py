"""AMG-preconditioned BiCGStab (optional pyamg) against a direct solve."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from torchsurf.errors import InputError, SolverError
from torchsurf.linalg import amg

pytestmark = pytest.mark.skipif(not amg.amg_available(), reason="pyamg not installed")


def _drift_diffusion(nx=40, tau=100.0, seed=0):
    """I - tau A for the grid operator A u = div(grad u - u grad log v): A v = 0, columns sum to 0."""
    rng = np.random.default_rng(seed)
    v = 0.2 + rng.random(nx * nx)
    idx = np.arange(nx * nx).reshape(nx, nx)
    p = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    q = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    theta = (v[q] - v[p]) / (v[q] + v[p])
    A = sp.coo_matrix((np.concatenate([1 - theta, 1 + theta]), (np.concatenate([p, q]), np.concatenate([q, p]))),
                      shape=(nx * nx, nx * nx)).tocsr()
    A = A - sp.diags(np.asarray(A.sum(0)).ravel())
    return sp.csr_matrix(sp.identity(nx * nx) - tau * A), v


def test_amg_bicgstab_matches_the_direct_solve():
    M, v = _drift_diffusion()
    b = v * (1 + 0.1 * np.random.default_rng(1).random(v.size))
    exact = spl.spsolve(M.tocsc(), b)
    for scale in (v, None):  # the near-null vector speeds it up; the answer is the same
        x = amg.AMGSolver(M, scale, rtol=1e-12).solve(b)
        assert np.abs(x - exact).max() / np.abs(exact).max() < 1e-10
    assert abs(x.sum() - b.sum()) < 1e-9 * b.sum()  # columns of M sum to 1: mass


def test_amg_bad_input_and_no_convergence():
    M, v = _drift_diffusion(nx=10)
    with pytest.raises(InputError, match="positive"):
        amg.AMGSolver(M, -v)
    with pytest.raises(InputError, match="positive"):
        amg.AMGSolver(M, v[:-1])
    M, v = _drift_diffusion()  # more unknowns than the coarsest level's 500: iterative
    with pytest.raises(SolverError, match="did not reach"):
        amg.AMGSolver(M, v, rtol=1e-30, maxiter=2).solve(v)


def test_one_hierarchy_for_several_matrices_solves_each():
    systems = [_drift_diffusion(seed=seed) for seed in (0, 1, 2)]  # one pattern, three drifts
    matrices, scales = [M for M, _ in systems], [v for _, v in systems]
    shared = amg.AMGSolver(matrices, scales, rtol=1e-12)
    by_function = amg.AMGSolver(lambda k: matrices[k], scales, rtol=1e-12)
    for k, (M, v) in enumerate(systems):
        exact = spl.spsolve(M.tocsc(), v)
        x = shared.solve(v, k=k)
        assert np.abs(x - exact).max() / np.abs(exact).max() < 1e-10
        assert np.array_equal(by_function.solve(v, k=k), x)  # the same matrices, read through a function


def test_several_matrices_bad_input():
    M, v = _drift_diffusion(nx=30)
    other, _ = _drift_diffusion(nx=31)
    with pytest.raises(InputError, match="sparsity pattern"):
        amg.AMGSolver([M, sp.csr_matrix(other[:900, :900])], [v, v])
    with pytest.raises(InputError, match="as many scales"):
        amg.AMGSolver([M, M], [v])
    with pytest.raises(InputError, match="need their scales"):
        amg.AMGSolver(lambda k: M)
    with pytest.raises(InputError, match="at least one"):
        amg.AMGSolver([])
    with pytest.raises(InputError, match="not one of"):
        amg.AMGSolver([M, M], [v, v]).solve(v, k=2)
