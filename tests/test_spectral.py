"""Graph p-Laplacian operators, estimates and sub-steps (thesis ch. 4): closed forms, autograd,
finite differences, scipy references."""

import numpy as np
import pytest
import scipy.sparse as sp
import torch
from scipy.optimize import minimize
from scipy.sparse.linalg import eigsh

from torchsurf.errors import InputError
from torchsurf.loop import item_median
from torchsurf.spectral import (
    Graphs,
    cat_graphs,
    grid_graph,
    knn_graph,
    mesh_graph,
    ols_eigenvalue,
    p_energy,
    p_laplacian,
    p_normalize,
    p_orthogonality,
    p_rayleigh_gradient,
    p_rayleigh_quotient,
    psi,
    psi_inv,
    transformed_rayleigh_gradient,
    transformed_rayleigh_quotient,
)
from torchsurf.spectral.examples import octahedron_sphere
from torchsurf.spectral.prox import edge_prox, project_q_sphere
from torchsurf.spectral.subspace import append_orthonormal, project_out, scaled_basis
from torchsurf.structures import Meshes

LAMBDA_GT = (0.0463, 0.1114, 0.1143, 0.2361, 0.3067, 0.3294, 0.4410)


def scipy_laplacian(graphs: Graphs):
    L = graphs.laplacian()
    i = L.indices().numpy()
    return sp.coo_matrix((L.values().numpy(), (i[0], i[1])), shape=L.shape).tocsc()


def test_square_graph_gives_the_thesis_lambda_gt_row():
    g = grid_graph(15, diagonal="parallel")
    assert (g.n_verts, g.edges.shape[0]) == (225, 616)
    lam = np.sort(eigsh(scipy_laplacian(g), k=8, sigma=-1e-3, which="LM")[0])
    assert abs(lam[0]) < 1e-10
    # the thesis truncates (0.111486 -> 0.1114), spec §6.1
    np.testing.assert_array_equal(np.floor(lam[1:] * 1e4) / 1e4, LAMBDA_GT)
    four = np.sort(eigsh(scipy_laplacian(grid_graph(15)), k=3, sigma=-1e-3, which="LM")[0])
    assert abs(four[1] - 0.0463) > 1e-3  # the 4-neighbour grid does not match


def test_p_laplacian_at_p2_is_d_minus_w_and_identities(device):
    torch.manual_seed(0)
    v, f = octahedron_sphere(2)
    g = mesh_graph(Meshes([v], [f]).to(device), "cotan")
    x = torch.randn(g.n_verts, dtype=torch.float64).to(device)
    L = g.laplacian()
    torch.testing.assert_close(p_laplacian(g, x, 2.0), L @ x)
    for p in (1.2, 1.5, 3.0):
        y = p_laplacian(g, x, p)
        torch.testing.assert_close((x * y).sum(), p_energy(g, x, p)[0])  # <f, -Delta_p f> = E_p
        torch.testing.assert_close(p_laplacian(g, -2.5 * x, p), -(2.5 ** (p - 1)) * y)  # homogeneity
        torch.testing.assert_close(p_rayleigh_quotient(g, 3 * x, p), p_rayleigh_quotient(g, x, p))
        torch.testing.assert_close(psi_inv(psi(x, p), p), x)
    assert g.device.type == device and p_laplacian(g, x, 1.5).device == x.device
    assert float(p_laplacian(g, torch.ones_like(x), 1.5).abs().max()) < 1e-14


@pytest.mark.parametrize("p", [1.3, 1.7, 2.0, 2.5])
def test_rayleigh_gradient_closed_form_vs_autograd_vs_finite_differences(p, device):
    g = cat_graphs([grid_graph(4, 5, diagonal="parallel"), knn_graph(torch.rand(12, 2, dtype=torch.float64,
                                                                               generator=torch.Generator().manual_seed(1)), 3)])
    g = g.to(device)
    x = torch.randn(g.n_verts, dtype=torch.float64, generator=torch.Generator().manual_seed(2)).to(device)
    x.requires_grad_(True)
    R = p_rayleigh_quotient(g, x, p)
    auto = torch.autograd.grad(R.sum(), x)[0]
    torch.testing.assert_close(p_rayleigh_gradient(g, x.detach(), p), auto, rtol=1e-10, atol=1e-12)
    assert torch.autograd.gradcheck(lambda z: p_rayleigh_quotient(g, z, p), (x,))
    if p <= 2:  # the transformed quotient is C^1 only for p <= 2 (spec §3.1)
        u = psi(x.detach(), p).requires_grad_(True)
        auto = torch.autograd.grad(transformed_rayleigh_quotient(g, u, p).sum(), u)[0]
        torch.testing.assert_close(transformed_rayleigh_gradient(g, u.detach(), p), auto, rtol=1e-9, atol=1e-12)
        assert torch.autograd.gradcheck(lambda z: transformed_rayleigh_quotient(g, z, p), (u,))
        # Euler: the gradient of a degree-0 homogeneous function is orthogonal to u, per graph
        gr = transformed_rayleigh_gradient(g, u.detach(), p)
        dots = torch.zeros(2, dtype=torch.float64, device=device).index_add_(0, g.vertex_batch, gr * u.detach())
        assert float(dots.abs().max()) < 1e-12


def test_ols_eigenvalue_rmsr_and_porth():
    g = grid_graph(6, 7, diagonal="parallel")
    lam, vec = np.linalg.eigh(scipy_laplacian(g).toarray())
    f = torch.as_tensor(vec[:, 3])
    ols, rmsr = ols_eigenvalue(g, f, 2.0)
    assert abs(float(ols[0]) - lam[3]) < 1e-12 and float(rmsr[0]) < 1e-13
    # a perturbed vector: OLS slope and RMSR equal a direct orthogonal fit of the points (numpy SVD)
    h = p_normalize(g, f + 0.05 * torch.as_tensor(vec[:, 5]) + 0.01, 1.5)
    x, y = psi(h, 1.5).numpy(), p_laplacian(g, h, 1.5).numpy()
    _, s, vt = np.linalg.svd(np.stack([x, y], 1), full_matrices=False)
    ols, rmsr = ols_eigenvalue(g, h, 1.5)
    assert abs(float(ols[0]) - vt[0, 1] / vt[0, 0]) < 1e-12
    assert abs(float(rmsr[0]) - s[1] / np.sqrt(g.n_verts)) < 1e-14
    # RMSR is taken at ||f||_p = 1: invariant under f -> c f
    torch.testing.assert_close(ols_eigenvalue(g, 7 * h, 1.5)[1], rmsr)
    F = torch.as_tensor(vec[:, :4])
    porth = p_orthogonality(g, F, 2.0)
    assert porth.shape == (1, 4) and float(porth.max()) < 1e-14
    F[:, 2] += 0.1 * F[:, 1]
    assert float(p_orthogonality(g, F, 2.0)[0, 2]) > 1e-3


def assert_prox_is_global(v: np.ndarray, gam: np.ndarray, p: float) -> None:
    """edge_prox of the rows of ``v`` ``(n, 2)`` is no worse than multi-start Nelder-Mead."""
    n, q = v.shape[0], p / (p - 1)
    z1, z2 = edge_prox(torch.as_tensor(v[:, 0]), torch.as_tensor(v[:, 1]), torch.as_tensor(gam),
                       torch.full((n,), p, dtype=torch.float64))
    for i in range(n):
        def energy(z, c=v[i], g=gam[i]):
            a = np.sign(z[0]) * abs(z[0]) ** (q - 1) - np.sign(z[1]) * abs(z[1]) ** (q - 1)
            return abs(a) ** p + 0.5 * g * ((z[0] - c[0]) ** 2 + (z[1] - c[1]) ** 2)
        starts = [v[i], [0, 0], [v[i].mean()] * 2, v[i] / 2, [v[i, 0], -v[i, 0]], [v[i, 1], -v[i, 1]]]
        best = min(minimize(energy, s, method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-15}).fun for s in starts)
        assert energy([float(z1[i]), float(z2[i])]) <= best * (1 + 1e-9) + 1e-15, (i, v[i], gam[i])


@pytest.mark.parametrize("p", [1.2, 1.5, 1.8, 2.0])
def test_edge_prox_matches_brute_force(p):
    rng = np.random.default_rng(3)
    n = 25
    v = rng.normal(size=(n, 2)) * 10 ** rng.uniform(-2, 0.3, n)[:, None]
    assert_prox_is_global(v, rng.choice([0.5, 5.0, 50.0], n), p)


@pytest.mark.parametrize("p, v, gam", [(1.8, (0.09608, -0.005218), 5.0), (1.8, (0.3739, -0.02889), 5.0),
                                       (1.8, (0.2893, -0.0002108), 50.0), (1.2, (1.311, 0.134), 0.5)])
def test_edge_prox_polishes_every_basin(p, v, gam):
    """Inputs where the lowest sample of an earlier, polar sampling lay outside the global
    minimiser's basin (the other branch of the stationarity curve at p = 1.8, the bisector end
    instead of a narrow basin of the upper branch at p = 1.2): polishing only that sample ended
    0.05-1 % above the minimum."""
    assert_prox_is_global(np.array([v]), np.array([gam]), p)


def test_edge_prox_in_passes_equals_one_pass(monkeypatch):
    """edge_prox works in passes of PROX_CHUNK edges (cache-sized); the edges are independent,
    so the passes give the one-pass result, warm start and mixed p = 2 included."""
    import torchsurf.spectral.prox as prox

    gen = torch.Generator().manual_seed(3)
    m = 1000
    v1, v2 = (torch.randn(m, dtype=torch.float64, generator=gen) for _ in range(2))
    gamma = 0.5 + 10 * torch.rand(m, dtype=torch.float64, generator=gen)
    p = torch.tensor([1.2, 1.5, 1.8, 2.0], dtype=torch.float64).repeat(m // 4)
    z0 = (v1 + 0.1, v2 - 0.1)
    whole = edge_prox(v1, v2, gamma, p, z0)
    monkeypatch.setattr(prox, "PROX_CHUNK", 97)
    parts = edge_prox(v1, v2, gamma, p, z0)
    for a, b in zip(whole, parts):  # to rounding: vectorised pow differs from its scalar tail by an ulp
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


def test_project_q_sphere_is_a_stationary_point_on_the_sphere():
    torch.manual_seed(0)
    owner = torch.repeat_interleave(torch.arange(3), torch.tensor([40, 50, 30]))
    c = torch.randn(120, dtype=torch.float64) * torch.tensor([0.05, 0.4, 1.0], dtype=torch.float64)[owner]
    q = torch.tensor([6.0, 3.0, 2.0], dtype=torch.float64)
    y = project_q_sphere(c, q, owner, 3, max_iter=500)
    for b in range(3):
        yb, cb = y[owner == b], c[owner == b]
        assert abs(float((yb.abs() ** q[b]).sum()) - 1) < 1e-12
        nu = psi(yb, float(q[b]))
        gap = yb - cb
        tangent = gap - nu * (nu @ gap) / (nu @ nu)
        assert float(tangent.norm() / gap.norm()) < 1e-6
        # no point of a random sample of the sphere is closer
        trial = cb + 0.3 * torch.randn(200, cb.numel(), dtype=torch.float64, generator=torch.Generator().manual_seed(b))
        trial = trial / (trial.abs() ** q[b]).sum(1, keepdim=True) ** (1 / q[b])
        assert float((trial - cb).norm(dim=1).min()) >= float(gap.norm()) - 1e-12


def test_admm_t_step_is_the_weighted_projection():
    """t+ = argmin t^T D t - 2 t^T h over Phi^T t = 0 (spec §4.2) against a KKT solve; with
    per-edge penalties beta_e (edge_penalty="adaptive") the step minimises
    beta/2 |t - g1 + rho1/beta|^2 + sum_c beta_c/2 |(S t)_c - g2_c + rho2_c/beta_c|^2."""
    from torchsurf.spectral.admm import ADMMScheme

    g = grid_graph(5, 6, diagonal="parallel")
    n, m = g.n_verts, g.edges.shape[0]
    gen = torch.Generator().manual_seed(4)
    Phi = torch.randn(n, 3, dtype=torch.float64, generator=gen)
    D = 1 + g.valence().double()
    owner = g.vertex_batch
    dbasis = torch.zeros(n, 0, dtype=torch.float64)
    basis = torch.zeros(n, 0, dtype=torch.float64)
    for j in range(3):
        dbasis = append_orthonormal(dbasis, Phi[:, j] / D.sqrt(), owner, 1)
        basis = append_orthonormal(basis, Phi[:, j], owner, 1)
    Q = scaled_basis(basis, 1 / D.sqrt(), owner, 1)  # the same projector, from the unweighted basis
    torch.testing.assert_close(Q @ Q.T, dbasis @ dbasis.T, rtol=0, atol=1e-13)
    h = torch.randn(n, dtype=torch.float64, generator=gen)
    t = project_out(dbasis, h / D.sqrt(), owner, 1) / D.sqrt()

    def kkt_solve(diag, rhs):
        kkt = torch.zeros(n + 3, n + 3, dtype=torch.float64)
        kkt[:n, :n], kkt[:n, n:], kkt[n:, :n] = torch.diag(diag), Phi, Phi.T
        return torch.linalg.solve(kkt, torch.cat([rhs, torch.zeros(3, dtype=torch.float64)]))[:n]

    torch.testing.assert_close(t, kkt_solve(D, h), rtol=1e-12, atol=1e-12)
    scheme = ADMMScheme(g, torch.tensor([1.5]), basis, torch.randn(n, dtype=torch.float64, generator=gen))
    state = scheme.step(scheme.init(), torch.ones(1, dtype=torch.bool))
    assert float((Phi.T @ state["t"]).abs().max()) < 1e-12
    # per-edge penalties: the normal equations of the weighted quadratic, under Phi^T t = 0
    state = {**state, "beta_e": 5.0 * (1 + 9 * torch.rand(m, dtype=torch.float64, generator=gen)),
             "rho1": torch.randn(n, dtype=torch.float64, generator=gen),
             "rho2": torch.randn(2 * m, dtype=torch.float64, generator=gen)}
    i, j = g.edges[:, 0], g.edges[:, 1]
    S = torch.zeros(2 * m, n, dtype=torch.float64)
    S[torch.arange(m), i], S[m + torch.arange(m), j] = 1.0, 1.0
    bc = torch.cat([state["beta_e"]] * 2)
    target = state["g2"] - state["rho2"] / bc
    rhs = 5.0 * (state["g1"] - state["rho1"] / 5.0) + S.T @ (bc * target)
    ref = kkt_solve(5.0 + S.T @ bc, rhs)
    torch.testing.assert_close(scheme.step(state, torch.ones(1, dtype=torch.bool))["t"], ref, rtol=1e-11, atol=1e-12)


def test_item_median_per_item():
    gen = torch.Generator().manual_seed(0)
    owner = torch.tensor([2, 0, 1, 0, 2, 2, 1, 0, 0, 2, 1, 1, 1])
    x = torch.randn(owner.numel(), dtype=torch.float64, generator=gen)
    ref = torch.stack([x[owner == b].median() for b in range(3)])  # torch's median is the lower one
    torch.testing.assert_close(item_median(x, owner, 3), ref, rtol=0, atol=0)


def test_graph_builders_and_bad_input():
    v, f = octahedron_sphere(3)
    assert v.shape[0] == 258
    g = mesh_graph(Meshes([v, v[:6]], [f, torch.tensor([[0, 2, 4]])]))
    assert len(g) == 2 and g.edges.shape[0] == 768 + 3
    assert g.components().tolist() == [1, 4]  # the second mesh has 3 unreferenced vertices
    k = knn_graph(torch.rand(30, 3, dtype=torch.float64), 4)
    assert bool((k.edges[:, 0] < k.edges[:, 1]).all())
    with pytest.raises(InputError, match="weights must be finite and > 0"):
        Graphs(torch.tensor([[0, 1]]), torch.tensor([0.0], dtype=torch.float64), torch.tensor([0, 2]))
    with pytest.raises(InputError, match="different graphs"):
        Graphs(torch.tensor([[1, 2]]), torch.tensor([1.0], dtype=torch.float64), torch.tensor([0, 2, 4]))
    with pytest.raises(InputError, match="p must be finite and > 1"):
        p_laplacian(grid_graph(3), torch.zeros(9, dtype=torch.float64), 1.0)
    with pytest.raises(InputError, match="packed vertex function"):
        p_laplacian(grid_graph(3), torch.zeros(8, dtype=torch.float64), 1.5)
