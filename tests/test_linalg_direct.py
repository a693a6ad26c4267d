"""Direct solves of torchsurf.linalg: backends against scipy, gradients, factorization cache."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl
import torch

from torchsurf.errors import InputError, SolverError
from torchsurf.linalg import (cache_info, cholmod_available, clear_cache, direct, factorize,
                              from_scipy, solve)
from torchsurf.linalg import pardiso
from torchsurf.linalg.pattern import SparsityPattern

BACKENDS = ["superlu", "cholespy"] + (["cholmod"] if cholmod_available() else [])
CHOLESKY = [b for b in BACKENDS if b != "superlu"]
CHOLMOD = pytest.mark.skipif(not cholmod_available(), reason="scikit-sparse is not installed")


@pytest.fixture(autouse=True)
def fresh_cache():
    clear_cache()
    yield
    clear_cache()


def grid_laplacian(nx=8, shift=0.1):
    e = np.ones(nx)
    T = sp.diags([-e[:-1], 2 * e, -e[:-1]], [-1, 0, 1])
    I = sp.eye(nx)
    return (sp.kron(T, I) + sp.kron(I, T) + shift * sp.eye(nx * nx)).tocsr()


def nonsymmetric(nx=8):
    e = np.ones(nx)
    return (grid_laplacian(nx) + 0.8 * sp.kron(sp.eye(nx), sp.diags([-e[:-1], e], [-1, 0]))).tocsr()


def coo(indices, values, shape):
    return torch.sparse_coo_tensor(indices, values, shape, is_coalesced=True,
                                   check_invariants=False)


def symmetric_builder(A):
    """values(w) = (w + w^T) / 2 on A's pattern: symmetric for every w (for Cholesky gradchecks)."""
    _, perm = SparsityPattern(A.indices(), A.shape).transpose
    return lambda w: coo(A.indices(), (w + w[perm]) / 2, A.shape)


def rhs(n, k, seed=0, device="cpu"):
    return torch.from_numpy(np.random.default_rng(seed).standard_normal((n, k))).to(device)


@pytest.mark.parametrize("backend", BACKENDS + ["auto"])
def test_spd_solve_matches_scipy(backend, device):
    S = grid_laplacian()
    B = rhs(S.shape[0], 3, device=device)
    ref = spl.spsolve(S.tocsc(), B.cpu().numpy())
    A = from_scipy(S, device=device)
    X = solve(A, B, backend=backend)
    assert X.device == B.device  # host backends copy B to the CPU and the solution back
    np.testing.assert_allclose(X.cpu().numpy(), ref, rtol=1e-10, atol=1e-12)
    x = solve(A, B[:, 0], backend=backend)
    assert x.shape == (S.shape[0],) and x.device == B.device
    np.testing.assert_allclose(x.cpu().numpy(), ref[:, 0], rtol=1e-10, atol=1e-12)


def test_auto_picks_cholesky_for_spd_and_lu_otherwise(device):
    # CHOLMOD (scikit-sparse) solves on the host; cholespy solves on the matrix's device
    expect = "cholmod" if cholmod_available() and device == "cpu" else "cholespy"
    assert factorize(from_scipy(grid_laplacian(), device=device)).backend == expect
    N = nonsymmetric()
    f = factorize(from_scipy(N, device=device))
    assert f.backend == "superlu" and f.device.type == device
    B = rhs(N.shape[0], 2)
    np.testing.assert_allclose(f.solve(B.to(device)).cpu().numpy(), spl.spsolve(N.tocsc(), B.numpy()), rtol=1e-10)
    np.testing.assert_allclose(f.solve_transpose(B.to(device)).cpu().numpy(), spl.spsolve(N.T.tocsc(), B.numpy()),
                               rtol=1e-10)


def test_superlu_pivots_a_structurally_symmetric_matrix_without_diagonal(device):
    """Zero diagonal blocks (a saddle-point-like [[0, B], [B^T, 0]] pattern plus noise): the LU
    must pivot rows, also under the symmetric fill-reducing column order."""
    rng = np.random.default_rng(0)
    Bm = sp.random(30, 30, density=0.2, random_state=1) + sp.eye(30)
    A = sp.bmat([[None, Bm], [Bm.T, None]]).tocsr()
    A.data = A.data * rng.uniform(0.5, 2.0, A.nnz)  # numerically non-symmetric
    B = rhs(A.shape[0], 2)
    f = factorize(from_scipy(A, device=device), backend="superlu")
    np.testing.assert_allclose(f.solve(B.to(device)).cpu().numpy(), spl.spsolve(A.tocsc(), B.numpy()), rtol=1e-9)
    np.testing.assert_allclose(f.solve_transpose(B.to(device)).cpu().numpy(), spl.spsolve(A.T.tocsc(), B.numpy()),
                               rtol=1e-9)


def test_auto_falls_back_to_lu_for_symmetric_indefinite(device):
    S = grid_laplacian(shift=-1.0)  # positive diagonal, but eigenvalues on both sides of 0
    B = rhs(S.shape[0], 2)
    f = factorize(from_scipy(S, device=device))
    assert f.backend == "superlu"
    assert cache_info()["factorizations"] == 2  # the failed Cholesky attempt, then LU
    np.testing.assert_allclose(f.solve(B.to(device)).cpu().numpy(), spl.spsolve(S.tocsc(), B.numpy()), rtol=1e-9)


@pytest.mark.parametrize("backend", CHOLESKY)
def test_cholesky_backends_reject_non_spd(backend, device):
    with pytest.raises(SolverError, match="not positive definite"):
        factorize(from_scipy(grid_laplacian(shift=-1.0), device=device), backend=backend)
    with pytest.raises(SolverError, match="rows 0, 1"):
        factorize(from_scipy(sp.diags([-1.0, 0.0, 2.0]), device=device), backend=backend)
    with pytest.raises(InputError, match="symmetric"):
        factorize(from_scipy(nonsymmetric(), device=device), backend=backend)


@pytest.mark.parametrize("backend", BACKENDS + ["auto"])
def test_simplicial_mode_solves_as_the_default_mode(backend, device):
    S = grid_laplacian()
    B = rhs(S.shape[0], 3, device=device)
    A = from_scipy(S, device=device)
    simplicial, supernodal = factorize(A, backend, mode="simplicial"), factorize(A, backend)
    assert simplicial is not supernodal  # the mode is part of the cache key
    np.testing.assert_allclose(simplicial.solve(B).cpu().numpy(), supernodal.solve(B).cpu().numpy(), rtol=1e-12)


@CHOLMOD
def test_simplicial_cholmod_rejects_indefinite_and_auto_falls_back():
    # CHOLMOD's simplicial LDL^T factors this symmetric indefinite matrix without complaint:
    # only the check on D stops it from passing as positive definite
    S = from_scipy(grid_laplacian(shift=-1.0))
    with pytest.raises(SolverError, match="not positive definite"):
        factorize(S, backend="cholmod", mode="simplicial")
    assert factorize(S, mode="simplicial").backend == "superlu"
    assert factorize(from_scipy(grid_laplacian()), mode="simplicial").backend == "cholmod"


def test_singular_matrix_raises_solver_error(device):
    singular = from_scipy(sp.csr_matrix(np.array([[1.0, 1.0], [1.0, 1.0]])), device=device)
    with pytest.raises(SolverError, match="singular"):
        solve(singular, torch.ones(2, dtype=torch.float64, device=device))


@pytest.mark.parametrize("backend", BACKENDS + ["auto"])
def test_gradcheck_values_and_b(backend, device):
    A = from_scipy(grid_laplacian(nx=4, shift=0.5), device=device)
    build = symmetric_builder(A)
    w = A.values().clone().requires_grad_()
    B = rhs(16, 2, device=device).requires_grad_()
    assert torch.autograd.gradcheck(lambda w, B: solve(build(w), B, backend=backend), (w, B))
    b = B[:, 0].detach().clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda b: solve(A, b, backend=backend), (b,))


def test_gradcheck_nonsymmetric_values_and_transposed_solve(device):
    A = from_scipy(nonsymmetric(nx=4), device=device)
    v = A.values().clone().requires_grad_()
    B = rhs(16, 2, device=device).requires_grad_()
    assert torch.autograd.gradcheck(lambda v, B: solve(coo(A.indices(), v, A.shape), B), (v, B))
    f = factorize(A)
    assert torch.autograd.gradcheck(f.solve_transpose, (B,))
    assert torch.autograd.gradcheck(f.solve, (B,))


def test_value_gradient_matches_dense_solve(device):
    S = nonsymmetric(nx=5)
    A = from_scipy(S, device=device)
    v = A.values().clone().requires_grad_()
    B = rhs(25, 3, device=device)
    (solve(coo(A.indices(), v, A.shape), B) ** 2).sum().backward()
    dense = torch.from_numpy(S.toarray()).to(device).requires_grad_()
    (torch.linalg.solve(dense, B) ** 2).sum().backward()
    row, col = A.indices()
    torch.testing.assert_close(v.grad, dense.grad[row, col], rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS + ["auto"])
def test_factorization_is_reused_until_values_change(backend, device):
    S = grid_laplacian()
    A = from_scipy(S, device=device)
    v = A.values().clone().requires_grad_()
    solve(coo(A.indices(), v, A.shape), rhs(64, 2, device=device), backend=backend).sum().backward()
    solve(A, rhs(64, 1, seed=1, device=device), backend=backend)
    solve(from_scipy(S, device=device), rhs(64, 1, seed=2, device=device), backend=backend)  # equal values, new tensor
    info = cache_info()
    assert info["factorizations"] == 1 and info["hits"] == 2 and info["size"] == 1
    A2 = from_scipy(grid_laplacian(shift=0.3), device=device)  # same pattern, new values
    x = solve(A2, rhs(64, 1, device=device)[:, 0], backend=backend)
    np.testing.assert_allclose(x.cpu().numpy(), spl.spsolve(grid_laplacian(shift=0.3).tocsc(),
                                                      rhs(64, 1)[:, 0].numpy()), rtol=1e-10)
    info = cache_info()
    assert info["factorizations"] == 2 and info["patterns"] == 1
    # CHOLMOD keeps its symbolic analysis per pattern; the others analyse every matrix.
    assert info["analyses"] == (1 if factorize(A2, backend).backend == "cholmod" else 2)


@CHOLMOD
def test_cholmod_reuses_the_symbolic_analysis():
    for shift in (0.1, 0.2, 0.3):
        factorize(from_scipy(grid_laplacian(shift=shift)), backend="cholmod")
    assert cache_info()["analyses"] == 1 and cache_info()["factorizations"] == 3


def test_in_place_change_of_values_is_not_served_stale(device):
    A = from_scipy(grid_laplacian(), device=device)
    b = rhs(64, 1, device=device)[:, 0]
    x1 = solve(A, b)
    A.values().mul_(2.0)
    torch.testing.assert_close(solve(A, b), x1 / 2)
    assert cache_info()["factorizations"] == 2


def test_cache_is_bounded_and_least_recently_used(monkeypatch):
    monkeypatch.setattr(direct, "CACHE_SIZE", 2)
    mats = [from_scipy(grid_laplacian(shift=s)) for s in (0.1, 0.2, 0.3)]
    b = rhs(64, 1)
    for A in mats:
        solve(A, b, backend="superlu")
    assert cache_info()["size"] == 2 and cache_info()["factorizations"] == 3
    solve(mats[2], b, backend="superlu")  # cached
    solve(mats[0], b, backend="superlu")  # evicted: refactored
    assert cache_info()["factorizations"] == 4 and cache_info()["hits"] == 1


def test_float32_solve(device):
    S = grid_laplacian()
    B = rhs(64, 2)
    for backend in BACKENDS:
        x = solve(from_scipy(S, dtype=torch.float32, device=device), B.float().to(device), backend=backend)
        assert x.dtype == torch.float32 and x.device.type == device
        np.testing.assert_allclose(x.cpu().numpy(), spl.spsolve(S.tocsc(), B.numpy()), rtol=1e-4,
                                   atol=1e-5)


def test_bad_inputs_raise_input_error(device):
    A = from_scipy(grid_laplacian(), device=device)
    B = rhs(64, 2, device=device)
    with pytest.raises(InputError, match="square"):
        solve(from_scipy(sp.random(4, 5, 0.5, random_state=0), device=device), torch.ones(4, dtype=torch.float64))
    with pytest.raises(InputError, match=r"shape \(64,\) or \(64, k\)"):
        solve(A, rhs(63, 2, device=device))
    with pytest.raises(InputError, match="B is on meta"):
        solve(A, B.to("meta"))
    with pytest.raises(InputError, match="dtype"):
        solve(A, B.float())
    with pytest.raises(InputError, match="sparse_coo_tensor"):
        solve(A.to_dense(), B)
    with pytest.raises(InputError, match="backend must be one of"):
        solve(A, B, backend="umfpack")
    with pytest.raises(InputError, match="mode must be one of"):
        factorize(A, mode="auto")
    B[5, 0] = float("inf")
    with pytest.raises(InputError, match="B has 1 non-finite"):
        solve(A, B)
    with pytest.raises(InputError, match="non-finite values"):
        solve(coo(A.indices(), A.values() * float("nan"), A.shape), rhs(64, 1, device=device))
    with pytest.raises(InputError, match="float32 or float64"):
        factorize(A.to(torch.bfloat16))


@pytest.mark.skipif(cholmod_available(), reason="scikit-sparse is installed")
def test_cholmod_backend_without_scikit_sparse_is_an_input_error():
    with pytest.raises(InputError, match="scikit-sparse"):
        factorize(from_scipy(grid_laplacian()), backend="cholmod")


@pytest.mark.parametrize("backend", BACKENDS)
def test_many_columns_solve_and_gradient_stay_on_device(backend, device):
    S = grid_laplacian()
    A = from_scipy(S, device=device)
    build = symmetric_builder(A)
    w = A.values().clone().requires_grad_()
    B = rhs(64, 130, device=device).requires_grad_()  # > 128 columns: cholespy's CUDA chunking
    X = solve(build(w), B, backend=backend)
    assert X.device == B.device
    np.testing.assert_allclose(X.detach().cpu().numpy(), spl.spsolve(S.tocsc(), B.detach().cpu()
                                                                      .numpy()), rtol=1e-9)
    X.sum().backward()
    assert w.grad.device == B.device and B.grad.device == B.device


# ------------------------------------------------------------------ PARDISO (optional pypardiso)

needs_pardiso = pytest.mark.skipif(not pardiso.pardiso_available(), reason="pypardiso / MKL not installed")


def _drift_matrix(nx=12, seed=0):
    """A structurally symmetric, column diagonally dominant, non-symmetric M-matrix I - L_theta."""
    rng = np.random.default_rng(seed)
    L = sp.csr_matrix(grid_laplacian(nx, shift=0.0))
    upper = sp.triu(L, 1).tocoo()
    theta = rng.uniform(-0.9, 0.9, upper.nnz)
    off = sp.coo_matrix((-upper.data * (1 - theta), (upper.row, upper.col)), L.shape) \
        + sp.coo_matrix((-upper.data * (1 + theta), (upper.col, upper.row)), L.shape)
    A = off - sp.diags(np.asarray(off.sum(0)).ravel())  # columns sum to 0
    M = sp.csr_matrix(sp.identity(L.shape[0]) - 5.0 * A)
    M.sort_indices()
    return M


@needs_pardiso
def test_pardiso_lu_solves_and_keeps_several_factors():
    M0, M1 = _drift_matrix(seed=0), _drift_matrix(seed=1)
    assert np.array_equal(M0.indices, M1.indices) and (M0 != M0.T).nnz
    b = np.random.default_rng(2).standard_normal(M0.shape[0])
    lu = pardiso.PardisoLU(M0, factors=2)
    lu.refactor(M1.data, 1)
    for slot, M in ((0, M0), (1, M1)):
        x = lu.solve(b, slot)
        assert np.allclose(x, spl.spsolve(M.tocsc(), b), rtol=1e-12, atol=1e-13)
    lu.refactor(M1.data, 0)  # a new numeric factorization on the same analysis
    assert np.allclose(lu.solve(b, 0), lu.solve(b, 1), rtol=1e-14, atol=1e-15)


@needs_pardiso
def test_pardiso_lu_bad_input():
    M = _drift_matrix()
    with pytest.raises(InputError, match="square float64 CSR"):
        pardiso.PardisoLU(M[:, :-1].tocsr())
    with pytest.raises(InputError, match="square float64 CSR"):
        pardiso.PardisoLU(M.astype(np.float32))
    no_diagonal = sp.csr_matrix(M - sp.diags(M.diagonal()))
    no_diagonal.eliminate_zeros()
    no_diagonal.sort_indices()
    with pytest.raises(InputError, match="every diagonal entry"):
        pardiso.PardisoLU(no_diagonal)
    lu = pardiso.PardisoLU(M)
    with pytest.raises(InputError, match="b must be"):
        lu.solve(np.ones(M.shape[0] + 1))
    with pytest.raises(InputError, match="slot"):
        lu.solve(np.ones(M.shape[0]), 1)
    with pytest.raises(InputError, match="slot"):
        lu.refactor(M.data, 1)
    with pytest.raises(InputError, match="slot"):
        lu.refactor(M.data[:-1], 0)
