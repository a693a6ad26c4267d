"""Batched CG and BiCGStab of torchsurf.linalg against scipy direct solves."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl
import torch

from torchsurf.errors import InputError, NonFiniteError, SolverError
from torchsurf.linalg import SparseMatrix, bicgstab, cg, from_scipy

pytestmark = pytest.mark.filterwarnings("ignore:Sparse CSR tensor support is in beta")
NX = 12  # grid side: n = 144 unknowns


def grid_laplacian(nx=NX, shift=0.1):
    """5-point Laplacian of an nx x nx grid (Dirichlet) plus shift * I: SPD, diagonal 4 + shift."""
    e = np.ones(nx)
    T = sp.diags([-e[:-1], 2 * e, -e[:-1]], [-1, 0, 1])
    I = sp.eye(nx)
    return (sp.kron(T, I) + sp.kron(I, T) + shift * sp.eye(nx * nx)).tocsr()


def convection_diffusion(nx=NX):
    """Non-symmetric: the grid Laplacian plus an upwind convection term."""
    e = np.ones(nx)
    D = sp.diags([-e[:-1], e], [-1, 0])
    return (grid_laplacian(nx) + 0.8 * sp.kron(sp.eye(nx), D)).tocsr()


def eigenvector(k, l, nx=NX):
    """Eigenvector of grid_laplacian (sin x sin modes)."""
    s = np.arange(1, nx + 1)
    return np.kron(np.sin(np.pi * k * s / (nx + 1)), np.sin(np.pi * l * s / (nx + 1)))


def rhs(n, k, seed=0, device="cpu"):
    return torch.from_numpy(np.random.default_rng(seed).standard_normal((n, k))).to(device)


def operators(S, device):
    A = from_scipy(S, device=device)
    csr = torch.sparse_csr_tensor(torch.from_numpy(S.indptr), torch.from_numpy(S.indices),
                                  torch.from_numpy(S.data), S.shape, device=device)
    M = SparseMatrix.from_coo(A)
    return {"coo": A, "csr": csr, "SparseMatrix": M}


@pytest.mark.parametrize("kind", ["coo", "csr", "SparseMatrix", "callable"])
def test_cg_multi_rhs_matches_scipy(kind, device):
    S = grid_laplacian()
    ops = operators(S, device)
    A = ops.get(kind, ops["SparseMatrix"].matmul)
    B = rhs(S.shape[0], 4, device=device)
    res = cg(A, B, rtol=1e-12, preconditioner=None if kind == "callable" else "jacobi")
    assert res.solution.device == B.device
    ref = spl.spsolve(S.tocsc(), B.cpu().numpy())
    np.testing.assert_allclose(res.solution.cpu().numpy(), ref, rtol=0, atol=1e-9)
    assert res.converged.all() and (res.residuals <= 1e-12).all()
    assert res.iterations.shape == (4,) and (res.iterations > 5).all()


def test_cg_vector_rhs_gives_scalar_stats(device):
    S = grid_laplacian()
    b = rhs(S.shape[0], 1, device=device)[:, 0]
    res = cg(from_scipy(S, device=device), b)
    assert res.solution.shape == b.shape and res.iterations.dim() == 0 and bool(res.converged)
    np.testing.assert_allclose(res.solution.cpu().numpy(), spl.spsolve(S.tocsc(), b.cpu().numpy()), atol=1e-8)


def test_cg_columns_converge_and_freeze_independently(device):
    S = grid_laplacian()
    A = from_scipy(S, device=device)
    n = S.shape[0]
    three_modes = eigenvector(1, 1) + eigenvector(2, 3) + eigenvector(5, 4)
    B = torch.stack([torch.zeros(n, dtype=torch.float64), torch.from_numpy(eigenvector(2, 1)),
                     torch.from_numpy(three_modes), rhs(n, 1)[:, 0]], 1).to(device)
    res = cg(A, B, rtol=1e-10)
    # CG needs one iteration per distinct eigenvalue present in b (Jacobi is a scalar here).
    assert res.iterations.tolist()[:3] == [0, 1, 3] and res.iterations[3] > 10
    assert torch.all(res.solution[:, 0] == 0)
    np.testing.assert_allclose(res.solution.cpu().numpy(), spl.spsolve(S.tocsc(), B.cpu().numpy()), atol=1e-9)
    # Frozen columns do not move while the others iterate: stopping early leaves them identical.
    short = cg(A, B, rtol=1e-10, maxiter=3, raise_on_fail=False)
    assert torch.equal(short.solution[:, :3], res.solution[:, :3])
    assert short.converged.tolist() == [True, True, True, False]


def test_cg_initial_guess_at_the_solution_needs_no_iteration(device):
    S = grid_laplacian()
    B = rhs(S.shape[0], 2)
    x = torch.from_numpy(spl.spsolve(S.tocsc(), B.numpy())).to(device)
    res = cg(from_scipy(S, device=device), B.to(device), x0=x, rtol=1e-8)
    assert res.iterations.tolist() == [0, 0]


def test_cg_raises_when_it_does_not_converge(device):
    S = grid_laplacian()
    A = from_scipy(S, device=device)
    B = rhs(S.shape[0], 3, device=device)
    with pytest.raises(SolverError, match=r"did not converge within maxiter=4 .*columns 0, 1, 2"):
        cg(A, B, maxiter=4)
    res = cg(A, B, maxiter=4, raise_on_fail=False)
    assert not res.converged.any() and (res.residuals > 1e-3).all() and (res.iterations == 4).all()


def test_cg_breakdown_on_indefinite_matrix(device):
    indefinite = from_scipy(sp.csr_matrix(np.array([[1.0, 2.0], [2.0, 1.0]])), device=device)  # eigenvalues 3, -1
    b = torch.tensor([1.0, -1.0], dtype=torch.float64, device=device)
    with pytest.raises(SolverError, match="not symmetric positive definite"):
        cg(indefinite, b)
    with pytest.raises(SolverError, match="non-positive diagonal"):
        cg(from_scipy(grid_laplacian(shift=-5.0), device=device), rhs(NX * NX, 1, device=device))
    with pytest.raises(SolverError, match=r"p\^T A p <= 0"):
        cg(from_scipy(sp.diags([1.0, -1.0]), device=device),
           torch.tensor([0.0, 1.0], dtype=torch.float64, device=device), preconditioner=None)


def test_non_finite_input_and_iterates_raise(device):
    S = grid_laplacian()
    A = from_scipy(S, device=device)
    B = rhs(S.shape[0], 2, device=device)
    B[3, 1] = float("nan")
    with pytest.raises(InputError, match="B has 1 non-finite"):
        cg(A, B)
    with pytest.raises(InputError, match="non-finite values"):
        bicgstab(torch.sparse_coo_tensor(A.indices(), A.values() * float("inf"), A.shape), B)

    calls = []

    def poisoned(X):  # call 1: the first iteration (x0 = 0 needs no initial residual product)
        calls.append(1)
        Y = A @ X
        return Y * float("nan") if len(calls) == 1 else Y

    for solver in (cg, bicgstab):
        calls.clear()
        with pytest.raises(NonFiniteError) as err:
            solver(poisoned, rhs(S.shape[0], 2, device=device), preconditioner=None)
        assert err.value.iteration == 1


@pytest.mark.parametrize("preconditioner", ["jacobi", None])
def test_bicgstab_multi_rhs_matches_scipy(preconditioner, device):
    S = convection_diffusion()
    B = torch.cat([torch.zeros(S.shape[0], 1, dtype=torch.float64), rhs(S.shape[0], 3)], 1)
    res = bicgstab(from_scipy(S, device=device), B.to(device), rtol=1e-12, preconditioner=preconditioner)
    assert res.solution.device.type == device
    np.testing.assert_allclose(res.solution.cpu().numpy(), spl.spsolve(S.tocsc(), B.numpy()), atol=1e-9)
    assert res.converged.all() and (res.residuals <= 1e-12).all()
    assert res.iterations[0] == 0 and (res.iterations[1:] > 5).all()


def test_bicgstab_handles_symmetric_and_vector_input(device):
    S = grid_laplacian()
    b = rhs(S.shape[0], 1)[:, 0]
    res = bicgstab(SparseMatrix.from_coo(from_scipy(S, device=device)), b.to(device))
    np.testing.assert_allclose(res.solution.cpu().numpy(), spl.spsolve(S.tocsc(), b.numpy()), atol=1e-8)


def test_bicgstab_breakdown_and_zero_diagonal(device):
    rotation = from_scipy(sp.csr_matrix(np.array([[0.0, 1.0], [-1.0, 0.0]])), device=device)
    b = torch.tensor([1.0, 0.0], dtype=torch.float64, device=device)
    with pytest.raises(SolverError, match="bicgstab broke down at iteration 1"):
        bicgstab(rotation, b, preconditioner=None)
    with pytest.raises(InputError, match="zero diagonal"):
        bicgstab(rotation, b)


def test_bad_arguments_raise_input_error(device):
    S = grid_laplacian()
    A = from_scipy(S, device=device)
    n = S.shape[0]
    B = rhs(n, 2, device=device)
    with pytest.raises(InputError, match="square"):
        cg(from_scipy(sp.random(4, 5, 0.5, random_state=0), device=device), torch.ones(4, dtype=torch.float64))
    with pytest.raises(InputError, match=rf"shape \({n},\) or \({n}, k\)"):
        cg(A, rhs(n + 1, 2, device=device))
    with pytest.raises(InputError, match="B is on meta"):
        cg(A, B.to("meta"))
    with pytest.raises(InputError, match="dtype"):
        cg(A, B.float())
    with pytest.raises(InputError, match="x0 must have the shape"):
        cg(A, B, x0=B[:, :1])
    with pytest.raises(InputError, match="rtol"):
        cg(A, B, rtol=-1.0)
    with pytest.raises(InputError, match="maxiter"):
        bicgstab(A, B, maxiter=2.5)
    with pytest.raises(InputError, match="preconditioner must be"):
        cg(A, B, preconditioner="ilu")
    with pytest.raises(InputError, match="needs the diagonal"):
        cg(A.__matmul__, B)
    with pytest.raises(InputError, match="dense matrix"):
        cg(A.to_dense(), B)
    with pytest.raises(InputError, match="A returned"):
        cg(lambda X: X[:, :1], B, preconditioner=None)


def test_callable_preconditioner_is_used(device):
    S = grid_laplacian(shift=0.0)
    B = rhs(S.shape[0], 2, device=device)
    exact = spl.factorized(S.tocsc())  # a perfect preconditioner: converges in one iteration
    calls = []

    def apply(R):
        calls.append(1)
        return torch.from_numpy(exact(R.cpu().numpy())).to(R.device)

    res = cg(from_scipy(S, device=device), B, preconditioner=apply)
    assert res.iterations.tolist() == [1, 1]
    assert len(calls) == 1  # the first direction only: none after convergence


def test_grouped_cg_equals_separate_block_solves(device):
    """Block-diagonal system of three grids of different sizes and shifts: each (block, column)
    stops on its own tolerance, exactly as a solve of that block alone."""
    blocks = [grid_laplacian(n, shift) for n, shift in ((6, 0.1), (9, 1.0), (4, 0.01))]
    S = sp.block_diag(blocks).tocsr()
    sizes = [b.shape[0] for b in blocks]
    groups = torch.repeat_interleave(torch.arange(3), torch.tensor(sizes)).to(device)
    B = rhs(S.shape[0], 2, seed=3, device=device)
    B[:sizes[0]] *= 1e4  # a large block must not loosen the others' tolerance
    out = cg(from_scipy(S, device=device), B, rtol=1e-9, groups=groups)
    assert out.solution.device.type == device
    assert out.iterations.shape == (3, 2) and bool(out.converged.all())
    start = 0
    for g, (block, n) in enumerate(zip(blocks, sizes)):
        alone = cg(from_scipy(block, device=device), B[start:start + n], rtol=1e-9)
        assert torch.allclose(out.solution[start:start + n], alone.solution, rtol=1e-12, atol=1e-12)
        assert out.iterations[g].tolist() == alone.iterations.tolist()
        start += n
    ref = spl.spsolve(S.tocsc(), B.cpu().numpy())
    assert np.allclose(out.solution.cpu().numpy(), ref, rtol=1e-7, atol=1e-7 * np.abs(ref).max())
    with pytest.raises(InputError, match="groups must be"):
        cg(from_scipy(S, device=device), B, groups=groups[:-1])


@pytest.mark.parametrize("solver", [cg, bicgstab])
def test_initial_guess_is_not_modified(solver, device):
    """The iterate lives in its own buffer: a warm start handed in (e.g. a scheme's state) stays."""
    A = from_scipy(grid_laplacian(), device=device)
    B = rhs(A.shape[0], 3, device=device)
    for x0 in (torch.zeros_like(B), torch.zeros(3, B.shape[0], dtype=B.dtype, device=device).t()):
        kept = x0.clone()
        res = solver(A, B, x0=x0)
        assert torch.equal(x0, kept) and float(res.solution.abs().max()) > 0
