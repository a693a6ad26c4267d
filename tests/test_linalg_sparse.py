"""Sparse products and conversions of torchsurf.linalg against scipy and dense torch."""

import numpy as np
import pytest
import scipy.sparse as sp
import torch

from torchsurf.errors import InputError
from torchsurf.linalg import SparseMatrix, from_scipy, spmm, to_scipy

pytestmark = pytest.mark.filterwarnings("ignore:Sparse CSR tensor support is in beta")


def random_sparse(m, n, density=0.2, seed=0):
    return sp.random(m, n, density, random_state=seed, format="csr") + sp.eye(m, n, format="csr")


def coo(indices, values, shape):
    return torch.sparse_coo_tensor(indices, values, shape, is_coalesced=True,
                                   check_invariants=False)


@pytest.mark.parametrize("k", [None, 1, 3])
def test_spmm_matches_scipy(k, device):
    S = random_sparse(30, 20)
    X = torch.rand((20,) if k is None else (20, k), dtype=torch.float64)
    Y = spmm(from_scipy(S, device=device), X.to(device))
    assert Y.shape == ((30,) if k is None else (30, k)) and Y.device.type == device
    np.testing.assert_allclose(Y.cpu().numpy(), S @ X.numpy(), rtol=1e-13, atol=1e-14)


def test_spmm_sums_duplicates_of_uncoalesced_input(device):
    A = torch.sparse_coo_tensor([[0, 0, 1], [1, 1, 0]], [1.0, 2.0, 5.0], (2, 2),
                                dtype=torch.float64, check_invariants=False, device=device)
    assert not A.is_coalesced()
    Y = spmm(A, torch.tensor([1.0, 10.0], dtype=torch.float64, device=device))
    assert Y.tolist() == [30.0, 5.0]


def test_spmm_gradcheck_values_and_x(device):
    A = from_scipy(random_sparse(7, 5, 0.4, seed=1), device=device)
    v = A.values().clone().requires_grad_()
    X = torch.rand(5, 3, dtype=torch.float64).to(device).requires_grad_()

    def f(v, X):
        return spmm(coo(A.indices(), v, A.shape), X)

    assert torch.autograd.gradcheck(f, (v, X))
    assert torch.autograd.gradgradcheck(f, (v, X))
    assert torch.autograd.gradcheck(lambda v, x: spmm(coo(A.indices(), v, A.shape), x),
                                    (v, X[:, 0].detach().clone().requires_grad_()))


def test_spmm_value_gradient_reaches_the_builder_and_matches_dense(device):
    S = random_sparse(12, 9, 0.3, seed=2)
    A0 = from_scipy(S, device=device)
    w = torch.rand(A0.values().shape, dtype=torch.float64).to(device).requires_grad_()
    X = torch.rand(9, 2, dtype=torch.float64).to(device)
    (spmm(coo(A0.indices(), w.exp(), A0.shape), X) ** 2).sum().backward()
    w_dense = w.detach().clone().requires_grad_()
    dense = torch.zeros(12, 9, dtype=torch.float64, device=device).index_put((A0.indices()[0], A0.indices()[1]),
                                                               w_dense.exp())
    ((dense @ X) ** 2).sum().backward()
    torch.testing.assert_close(w.grad, w_dense.grad, rtol=1e-12, atol=1e-12)


def test_spmm_backward_is_edgewise_not_dense(device):
    n = 2_000_000  # a dense (n, n) gradient would need 32 TB
    idx = torch.arange(n, device=device).repeat(2, 1)
    v = torch.full((n,), 2.0, dtype=torch.float64, device=device, requires_grad=True)
    X = torch.rand(n, 2, dtype=torch.float64).to(device).requires_grad_()
    spmm(coo(idx, v, (n, n)), X).sum().backward()
    torch.testing.assert_close(v.grad, X.detach().sum(1))
    torch.testing.assert_close(X.grad, torch.full((n, 2), 2.0, dtype=torch.float64, device=device))


def test_sparse_matrix_products_match_scipy(device):
    S = random_sparse(40, 25, seed=3)
    M = SparseMatrix.from_coo(from_scipy(S, device=device))
    assert M.shape == (40, 25) and M.nnz == S.nnz and M.dtype == torch.float64 and M.device.type == device
    X = torch.rand(25, 3, dtype=torch.float64)
    Y = torch.rand(40, 4, dtype=torch.float64)
    Xd, Yd = X.to(device), Y.to(device)
    np.testing.assert_allclose((M @ Xd).cpu().numpy(), S @ X.numpy(), rtol=1e-13)
    np.testing.assert_allclose(M.matmul(Xd[:, 0]).cpu().numpy(), S @ X[:, 0].numpy(), rtol=1e-13)
    np.testing.assert_allclose((M.t() @ Yd).cpu().numpy(), S.T @ Y.numpy(), rtol=1e-13)
    np.testing.assert_allclose((M @ Xd.t().contiguous().t()).cpu().numpy(), S @ X.numpy(), rtol=1e-13)
    assert M.t().t() is M and M.t().shape == (25, 40)
    assert abs(M.to_scipy() - S).max() == 0


def test_sparse_matrix_diagonal_keeps_missing_entries_zero(device):
    S = sp.csr_matrix(np.array([[2.0, 1.0, 0.0], [0.0, 0.0, 3.0], [4.0, 0.0, -5.0]]))
    M = SparseMatrix.from_coo(from_scipy(S, device=device))
    assert M.diagonal().tolist() == [2.0, 0.0, -5.0]


def test_sparse_matrix_gradcheck_x_and_detached_values(device):
    A = from_scipy(random_sparse(8, 6, 0.4, seed=4), device=device)
    v = A.values().clone().requires_grad_()
    M = SparseMatrix.from_coo(coo(A.indices(), v, A.shape))
    X = torch.rand(6, 2, dtype=torch.float64).to(device).requires_grad_()
    X_cols = X.detach().t().contiguous().t().requires_grad_()  # column-major: per-column kernel
    for Xi in (X, X_cols, X[:, :1].detach().clone().requires_grad_()):
        assert torch.autograd.gradcheck(M.matmul, (Xi,))
        assert torch.autograd.gradgradcheck(M.matmul, (Xi,))
    assert not (M @ X.detach()).requires_grad  # values are frozen at construction


def test_sparse_matrix_from_csr_tensor(device):
    S = random_sparse(10, 10, seed=5)
    csr = torch.sparse_csr_tensor(torch.from_numpy(S.indptr), torch.from_numpy(S.indices),
                                  torch.from_numpy(S.data), S.shape, device=device)
    X = torch.rand(10, 2, dtype=torch.float64)
    np.testing.assert_allclose((SparseMatrix.from_csr(csr) @ X.to(device)).cpu().numpy(), S @ X.numpy(), rtol=1e-13)
    assert abs(to_scipy(csr) - S).max() == 0


def test_scipy_round_trip_sums_duplicates(device):
    S = sp.coo_matrix(([1.0, 2.0, 3.0], ([0, 0, 2], [1, 1, 0])), shape=(3, 4))
    A = from_scipy(S, dtype=torch.float32, device=device)
    assert A.is_coalesced() and A.dtype == torch.float32 and A.shape == (3, 4) and A.device.type == device
    assert A.indices().tolist() == [[0, 2], [1, 0]] and A.values().tolist() == [3.0, 3.0]
    B = to_scipy(A)
    assert isinstance(B, sp.csr_matrix) and (B != S.tocsr()).nnz == 0


def test_bad_inputs_raise_input_error(device):
    A = from_scipy(random_sparse(5, 4), device=device)
    X = torch.rand(4, 2, dtype=torch.float64, device=device)
    with pytest.raises(InputError, match="sparse_coo_tensor"):
        spmm(A.to_dense(), X)
    with pytest.raises(InputError, match=r"shape \(4,\) or \(4, k\)"):
        spmm(A, torch.rand(5, 2, dtype=torch.float64, device=device))
    with pytest.raises(InputError, match="dtype"):
        spmm(A, X.float())
    with pytest.raises(InputError, match="floating-point"):
        spmm(torch.sparse_coo_tensor([[0], [0]], [1], (2, 2), device=device), torch.ones(2, dtype=torch.int64))
    with pytest.raises(InputError, match=r"non-finite entries \(first at \(1, 0\)\)"):
        spmm(A, X.index_put((torch.tensor([1], device=device), torch.tensor([0], device=device)),
                            torch.tensor(float("nan"), dtype=X.dtype, device=device)))
    bad = coo(A.indices(), A.values().clone().index_fill_(0, torch.tensor([2], device=device), float("inf")),
              A.shape)
    with pytest.raises(InputError, match="non-finite values"):
        spmm(bad, X)
    with pytest.raises(InputError, match="non-finite values"):
        SparseMatrix.from_coo(bad)
    with pytest.raises(InputError, match="shape"):
        SparseMatrix.from_coo(A).matmul(torch.rand(3, dtype=torch.float64, device=device))
    # an operand on another device is named, not sent to a kernel (meta: a second device on any machine)
    with pytest.raises(InputError, match="is on meta but the matrix is on"):
        spmm(A, X.to("meta"))
    with pytest.raises(InputError, match="is on meta"):
        SparseMatrix.from_coo(A).matmul(X.to("meta"))
    with pytest.raises(InputError, match="sparse_csr_tensor"):
        SparseMatrix.from_csr(A)
    with pytest.raises(InputError, match="scipy sparse"):
        from_scipy(np.eye(3))
    with pytest.raises(InputError, match="to_scipy"):
        to_scipy(torch.eye(3))


def test_add_diagonal_reuses_pattern_and_differentiates(device):
    from torchsurf.linalg import add_diagonal

    n = 6
    dense = torch.diag(torch.arange(1.0, n + 1, dtype=torch.float64)) + torch.diag(torch.ones(n - 1, dtype=torch.float64), 1)
    dense = dense.to(device)
    A = dense.to_sparse()
    d = torch.rand(n, dtype=torch.float64).to(device)
    scale = torch.rand(n, dtype=torch.float64).to(device)
    out = add_diagonal(A, d, scale)
    assert torch.equal(out.indices(), A.indices())
    assert torch.allclose(out.to_dense(), scale[:, None] * dense + torch.diag(d))
    # a pattern without the full diagonal is merged
    B = torch.diag(torch.ones(n - 1, dtype=torch.float64, device=device), 1).to_sparse()
    assert torch.allclose(add_diagonal(B, 2.0).to_dense(), B.to_dense() + 2 * torch.eye(n, dtype=torch.float64, device=device))
    vals = A.values().clone().requires_grad_()
    dd = d.clone().requires_grad_()
    ss = scale.clone().requires_grad_()
    f = lambda v, x, s: add_diagonal(torch.sparse_coo_tensor(A.indices(), v, A.shape, is_coalesced=True), x, s).values()
    assert torch.autograd.gradcheck(f, (vals, dd, ss))


def test_pattern_built_coo_gradients_and_cached_index_data(device):
    from torchsurf.linalg import spmm
    from torchsurf.linalg.pattern import SparsityPattern, pattern_of

    dense = torch.tensor([[2.0, 1, 0], [0, 3, 4], [5, 0, 6]], dtype=torch.float64, device=device)
    plain = dense.to_sparse()
    pattern = SparsityPattern(plain.indices(), plain.shape)
    v = plain.values().clone().requires_grad_()
    A = pattern.coo(v)
    assert pattern_of(A) is pattern and pattern_of(plain) is not pattern
    W = torch.rand(3, 3, dtype=torch.float64).to(device)
    (A.to_dense() * W).sum().backward()  # dense gradient path
    rows, cols = plain.indices()
    assert torch.equal(v.grad, W[rows, cols])
    X = torch.rand(3, 2, dtype=torch.float64).to(device)
    assert torch.autograd.gradcheck(lambda val, x: spmm(pattern.coo(val), x), (v.detach().requires_grad_(), X.requires_grad_()))
    assert pattern.transpose is pattern.transpose and pattern.csr_index is pattern.csr_index
    t_pattern, perm = pattern.transpose
    assert torch.equal(torch.sparse_coo_tensor(t_pattern.indices, plain.values()[perm], (3, 3)).to_dense(), dense.T)
