"""p-eigenpairs by M-PGD and M-ADMM (thesis ch. 4): p = 2 against scipy, batching, Table 4.1."""

import numpy as np
import pytest
import torch
from scipy.sparse.linalg import eigsh

from torchsurf.errors import InputError
from torchsurf.loop import run
from torchsurf.spectral import (
    cat_graphs,
    edge_list_graph,
    grid_graph,
    laplacian_eigenpairs,
    mesh_graph,
    ols_eigenvalue,
    p_eigenpairs,
    psi,
    psi_inv,
)
from torchsurf.spectral.admm import ADMMScheme
from torchsurf.spectral.eigen import incremental_eigenpairs, random_start
from torchsurf.spectral.examples import octahedron_sphere
from torchsurf.spectral.plaplacian import transformed_rayleigh_quotient
from torchsurf.structures import Meshes
from torchsurf.structures.primitives import icosphere

PGD = {"method": "pgd", "alpha": 1.0, "line_search": True, "renormalize": True}


def small_sphere():
    v, f = octahedron_sphere(2)
    return mesh_graph(Meshes([v], [f]))


def reference(graphs, k):
    return np.sort(eigsh(graphs.laplacian().to_dense().numpy(), k=k, sigma=-1e-3, which="LM")[0])


@pytest.mark.parametrize("method,graph,k", [("pgd", "grid", 5), ("pgd", "sphere", 5), ("admm", "grid", 2),
                                            ("admm", "sphere", 4)])
def test_p2_eigenpairs_match_scipy(method, graph, k):
    g = grid_graph(6, 7, diagonal="parallel") if graph == "grid" else small_sphere()
    kw = PGD if method == "pgd" else {"method": "admm"}
    r = p_eigenpairs(g, 2.0, k, max_iter=4000, tol=1e-12, **kw)
    ref = reference(g, k)
    assert np.abs(r.lam_rp[0].numpy() - ref).max() < 1e-8
    assert np.abs(r.lam_ols[0].numpy() - ref).max() < 1e-8
    assert float(r.porth.max()) < 1e-12
    # ||f||_p = 1 and the eigen-equation residual is small
    assert torch.allclose(r.f.abs().pow(2).sum(0), torch.ones(k, dtype=torch.float64))
    assert float(r.rmsr.max()) < 1e-5


def test_batch_of_two_graphs_and_two_p_equals_separate_runs():
    a, b = grid_graph(5, 6, diagonal="parallel"), small_sphere()
    union = cat_graphs([a, b, a])
    ps = torch.tensor([1.6, 1.8, 2.0], dtype=torch.float64)
    starts = [torch.cat([random_start(a, 10 + j), random_start(b, 20 + j), random_start(a, 30 + j)]) for j in range(2)]
    batch = p_eigenpairs(union, ps, 3, max_iter=150, tol=1e-9, starts=starts, **PGD)
    ptr = union.vertex_ptr.tolist()
    for i, g in enumerate((a, b, a)):
        alone = p_eigenpairs(g, float(ps[i]), 3, max_iter=150, tol=1e-9,
                             starts=[s[ptr[i]:ptr[i + 1]] for s in starts], **PGD)
        torch.testing.assert_close(batch.f[ptr[i]:ptr[i + 1]], alone.f, rtol=0, atol=1e-10)
        torch.testing.assert_close(batch.lam_rp[i], alone.lam_rp[0], rtol=0, atol=1e-12)
        assert batch.iterations[i].tolist() == alone.iterations[0].tolist()


def test_table_4_1_p18_f2_admm_on_the_square():
    """Thesis Table 4.1, M-ADMM, p = 1.8, f2: lambda_Rp = lambda_OLS = 0.0706232 (a subset of the
    table; scripts/reproduce_tables4.py runs all of it)."""
    g = grid_graph(15, diagonal="parallel")
    r = p_eigenpairs(g, 1.8, 2, method="admm", init="continuation", continuation_step=0.2,
                     continuation_iter=400, max_iter=1000, tol=1e-10)
    assert abs(float(r.lam_rp[0, 1]) / 0.0706232 - 1) < 5e-3  # the bar: 1%
    assert abs(float(r.lam_ols[0, 1]) / float(r.lam_rp[0, 1]) - 1) < 5e-3
    assert float(r.porth[0, 1]) < 1e-6
    assert float(r.rmsr[0, 1]) < 1e-3


def test_bad_input():
    g = grid_graph(4)
    with pytest.raises(InputError, match="not connected"):
        p_eigenpairs(edge_list_graph([[0, 1], [2, 3]]), 1.5, 2)
    with pytest.raises(InputError, match="M-ADMM needs p in"):
        p_eigenpairs(g, 3.0, 2, method="admm")
    with pytest.raises(InputError, match="k must be an int"):
        p_eigenpairs(g, 1.5, 0)
    with pytest.raises(InputError, match="unknown spectral parameters"):
        p_eigenpairs(g, 1.5, 2, bogus=1)
    for init in ("random", "p2", "continuation"):
        with pytest.raises(InputError, match="eigenpairs need at least 17 vertices"):
            p_eigenpairs(g, 1.5, 17, init=init)
    with pytest.raises(InputError, match="not connected"):
        p_eigenpairs(edge_list_graph([[0, 1], [2, 3]]), 1.5, 2, init="continuation")


def test_admm_restart_breaks_the_sign_flip_cycle_on_a_sphere():
    """p = 2 on the 162-vertex icosphere (lambda_2 triple): from seed 2 the plain M-ADMM falls
    into a sign-flip cycle (g1 jumps to its antipode, R_p stays 9e-5 above lambda_2); with the
    restart the eigenpairs match eigsh to 1e-8 with pOrth <= 1e-12."""
    v, f = icosphere(2)
    g = mesh_graph(Meshes([v], [f]))
    ref = reference(g, 4)
    ones = torch.ones(g.n_verts, 1, dtype=torch.float64)
    plain = run(ADMMScheme(g, torch.tensor([2.0]), ones / ones.norm(), random_start(g, 2), restart=False), max_iter=1500,
                tol=1e-12, progress=False)
    assert not bool(plain.converged[0])
    assert float(transformed_rayleigh_quotient(g, plain.state["t"], 2.0)) - ref[1] > 1e-6
    r = p_eigenpairs(g, 2.0, 4, method="admm", max_iter=1500, tol=1e-12, seed=1)  # f2 from seed 2
    assert bool(r.converged.all())
    assert np.abs(r.lam_rp[0].numpy() - ref).max() < 1e-8
    assert np.abs(r.lam_ols[0].numpy() - ref).max() < 1e-8
    assert float(r.porth.max()) < 1e-12


def test_admm_adaptive_edge_penalties_break_the_nodal_cycle():
    """p = 1.8 on the 9 x 9 square: f2 is zero on 9 vertices (a nodal line). With one beta the
    exact per-edge prox keeps pushing the copies there off 0 and M-ADMM cycles (RMSR ~1e-5);
    raising beta_e on those edges only lets it converge (RMSR ~1e-7 in the same 1500 steps)."""
    g = grid_graph(9, diagonal="parallel")
    f2 = torch.as_tensor(eigsh(g.laplacian().to_dense().numpy(), k=2, sigma=-1e-3, which="LM")[1][:, 1])
    assert int((f2.abs() < 1e-12).sum()) == 9
    ones = torch.ones(g.n_verts, 1, dtype=torch.float64)
    rmsr, beta_e = {}, {}
    for mode in ("fixed", "adaptive"):
        out = run(ADMMScheme(g, torch.tensor([1.8]), ones / ones.norm(), psi(f2, 1.8), edge_penalty=mode),
                  max_iter=1500, tol=0.0, progress=False)
        rmsr[mode] = float(ols_eigenvalue(g, psi_inv(out.state["t"], 1.8), 1.8)[1][0])
        beta_e[mode] = out.state["beta_e"]
    assert rmsr["fixed"] > 3e-6 and rmsr["adaptive"] < 1e-6
    assert bool((beta_e["fixed"] == 5).all())
    raised = beta_e["adaptive"] > 5
    assert 0 < int(raised.sum()) < g.edges.shape[0] // 2  # a minority of the edges
    top = beta_e["adaptive"] == beta_e["adaptive"].max()
    assert bool((f2.abs() < 1e-12)[g.edges[top]].any(1).all())  # the largest penalties sit at the nodal line
    with pytest.raises(InputError, match="edge_penalty"):
        ADMMScheme(g, torch.tensor([1.8]), ones / ones.norm(), psi(f2, 1.8), edge_penalty="growing")


def test_candidate_starts_keep_the_lowest_rayleigh_quotient_per_graph():
    """A list of starts runs side by side; each graph keeps the candidate of lowest R_p, exactly
    the result of running that start alone."""
    a, b = grid_graph(5, 6, diagonal="parallel"), small_sphere()
    union = cat_graphs([a, b])
    cands = [torch.cat([random_start(a, 10 + s), random_start(b, 20 + s)]) for s in range(3)]
    kw = {**PGD, "max_iter": 60, "tol": 1e-9}
    both = incremental_eigenpairs(union, 1.6, 2, kw, starts=[cands])
    alone = [incremental_eigenpairs(union, 1.6, 2, kw, starts=[c]) for c in cands]
    lam = torch.stack([r.lam_rp[:, 1] for r in alone])  # (S, B)
    assert lam.min(0).values.tolist() != lam.max(0).values.tolist()  # the starts do differ
    pick = lam.argmin(0)
    ptr = union.vertex_ptr.tolist()
    for g in range(2):
        ref = alone[int(pick[g])]
        torch.testing.assert_close(both.f[ptr[g]:ptr[g + 1]], ref.f[ptr[g]:ptr[g + 1]], rtol=0, atol=1e-12)
        assert int(both.iterations[g, 1]) == int(ref.iterations[g, 1])


@pytest.mark.parametrize("shape", [(9, 7), (50, 40)])  # dense LAPACK path, shift-invert Lanczos path
def test_laplacian_eigenpairs_closed_form_of_grids(shape):
    """4-neighbour grid, unit weights: lambda = (2 - 2 cos(pi a / nx)) + (2 - 2 cos(pi b / ny));
    a union of two grids gives each its own eigenpairs, orthonormal, column 0 constant."""
    ny, nx = shape
    union = cat_graphs([grid_graph(ny, nx), grid_graph(4, 5)])
    vals, vecs = laplacian_eigenpairs(union, 6)
    closed = [sorted(4 - 2 * np.cos(np.pi * a / m) - 2 * np.cos(np.pi * b / n) for a in range(m) for b in range(n))[:6]
              for m, n in ((nx, ny), (5, 4))]
    np.testing.assert_allclose(vals.numpy(), np.array(closed), rtol=0, atol=1e-10)
    L = union.laplacian().to_dense()
    assert float((L @ vecs - vecs * vals[union.vertex_batch]).abs().max()) < 1e-10
    ptr = union.vertex_ptr.tolist()
    for lo, hi in zip(ptr[:-1], ptr[1:]):
        block = vecs[lo:hi]
        torch.testing.assert_close(block.T @ block, torch.eye(6, dtype=torch.float64), rtol=0, atol=1e-10)
        assert float(block[:, 0].std()) < 1e-10


@pytest.mark.parametrize("init", ["p2", "continuation"])
def test_p2_and_continuation_start_from_the_exact_linear_eigenvectors(monkeypatch, init):
    """The first level below p = 2 starts from psi_p of the eigenvectors of D - W (the square's
    f3 / f4 lie 2.5% apart, where the iterative schemes at p = 2 mix them)."""
    from torchsurf.spectral import eigen

    seen = []
    inner = eigen.incremental_eigenpairs

    def spy(graphs, p, k, params=None, progress=False, starts=None):
        seen.append((p, starts))
        return inner(graphs, p, k, params, progress, starts)

    monkeypatch.setattr(eigen, "incremental_eigenpairs", spy)
    g = grid_graph(15, diagonal="parallel")
    r = p_eigenpairs(g, 1.9, 4, init=init, n_starts=2, continuation_step=0.1, max_iter=2, continuation_iter=2,
                     method="pgd")
    assert len(seen) == 1 and float(torch.as_tensor(seen[0][0]).flatten()[0]) == pytest.approx(1.9)
    vecs = laplacian_eigenpairs(g, 5)[1]
    for j, cands in enumerate(seen[0][1], start=1):
        assert len(cands) == min(2, 5 - j)  # continuation also carries a spare fifth column
        for s, start in enumerate(cands):
            torch.testing.assert_close(start, psi(vecs[:, j + s], 1.9), rtol=0, atol=1e-12)
    assert r.iterations[0].tolist() == [0, 2, 2, 2]  # no scheme iterations at p = 2


def test_laplacian_preconditioner_removes_the_mesh_conditioning():
    """M-PGD's step is bound by the graph's conditioning; with M = L(w^(p/2)) + sigma I (the
    energy's p = 2 Hessian) it converges at p = 2 to eigsh's lambda_2 where the plain and the
    degree-scaled steps are still far off, and at p = 1.5 it gets the lower quotient."""
    v, f = icosphere(3)
    g = mesh_graph(Meshes([v * (1 + 0.2 * v[:, :1])], [f]), weights="kernel")
    lam2 = float(laplacian_eigenpairs(g, 2)[0][0, 1])
    kw = {**PGD, "max_iter": 1500, "tol": 1e-10, "seed": 3}
    runs = {pre: p_eigenpairs(g, 2.0, 2, precondition=pre, **kw) for pre in ("none", "degree", "laplacian")}
    assert bool(runs["laplacian"].converged[0, 1]) and abs(float(runs["laplacian"].lam_rp[0, 1]) - lam2) < 1e-8
    for pre in ("none", "degree"):
        assert not bool(runs[pre].converged[0, 1]) and float(runs[pre].lam_rp[0, 1]) - lam2 > 1e-6
    at15 = {pre: float(p_eigenpairs(g, 1.5, 2, precondition=pre, **{**kw, "max_iter": 300}).lam_rp[0, 1])
            for pre in ("none", "laplacian")}
    assert at15["laplacian"] < 0.9 * at15["none"]
    with pytest.raises(InputError, match="precondition"):
        p_eigenpairs(g, 1.5, 2, precondition="jacobi", **PGD)


def test_admm_over_relaxation_converges_faster_to_the_same_eigenpair():
    """p = 1.5 on the 11 x 11 square from psi_p of the p = 2 f2, 400 iterations: relaxation 1.6
    leaves a 30x smaller RMSR than the thesis's plain step (1.6e-6 against 5.0e-5), at the
    eigenvalue the plain step reaches only after thousands of iterations (0.20324217)."""
    g = grid_graph(11, diagonal="parallel")
    f2 = laplacian_eigenpairs(g, 2)[1][:, 1]
    ones = torch.ones(g.n_verts, 1, dtype=torch.float64)
    out = {a: run(ADMMScheme(g, torch.tensor([1.5]), ones / ones.norm(), psi(f2, 1.5), relaxation=a), max_iter=400,
                  tol=0.0, progress=False).state["t"] for a in (1.0, 1.6)}
    rmsr = {a: float(ols_eigenvalue(g, psi_inv(t, 1.5), 1.5)[1][0]) for a, t in out.items()}
    assert rmsr[1.6] < 0.1 * rmsr[1.0]
    lam = float(transformed_rayleigh_quotient(g, out[1.6], 1.5))
    assert abs(lam - 0.2032421676) < 1e-8
    with pytest.raises(InputError, match="relaxation"):
        ADMMScheme(g, torch.tensor([1.5]), ones / ones.norm(), psi(f2, 1.5), relaxation=2.0)
    with pytest.raises(InputError, match="relaxation"):
        p_eigenpairs(g, 1.5, 2, relaxation=0.0)


def test_residual_balancing_rescales_the_penalty_on_a_fine_mesh():
    """p = 1.5, f2 of a bumped 642-vertex icosphere (kernel weights) from psi_p of the p = 2 f2,
    stop rule at 1e-4: with the thesis's beta = 5 M-ADMM crawls and stops 4e-4 above the quotient
    of a long M-PGD run; with residual balancing it scales its penalties down and stops within 3e-5."""
    v, f = icosphere(3)
    r = 1 + 0.2 * torch.sin(2 * v[:, 0]) * torch.cos(v[:, 1])
    g = mesh_graph(Meshes([v * r[:, None]], [f]), weights="kernel")
    ref = float(p_eigenpairs(g, 1.5, 2, init="p2", max_iter=3000, tol=1e-9, precondition="laplacian",
                             **PGD).lam_rp[0, 1])
    kw = {"method": "admm", "init": "p2", "max_iter": 1000, "tol": 1e-4}
    fixed, balanced = (float(p_eigenpairs(g, 1.5, 2, residual_balancing=on, **kw).lam_rp[0, 1]) for on in (False, True))
    assert fixed - ref > 3e-4 and abs(balanced - ref) < 3e-5
    ones = torch.ones(g.n_verts, 1, dtype=torch.float64)
    t0 = psi(laplacian_eigenpairs(g, 2)[1][:, 1], 1.5)
    state = run(ADMMScheme(g, torch.tensor([1.5]), ones / ones.norm(), t0, residual_balancing=True), max_iter=60,
                tol=0.0, progress=False).state
    assert float(state["kappa"][0]) < 1


def test_residual_balancing_stops_halving_a_penalty_that_turns_unstable(monkeypatch):
    """The 258-vertex octahedron sphere, p = 1.5, f2 from psi_p of the p = 2 f2, relaxation 1.6:
    balancing halves beta on the start's transient, and at a small enough beta the non-convex
    splitting is unstable. The safeguard sees the augmented Lagrangian rise, doubles the penalty back
    and floors it, so the quotient after 200 iterations stays near that of the thesis's fixed
    beta = 5; without it (an infinite threshold) the floor never engages and the iterate leaves the
    eigenvector, ten times farther from the fixed-beta quotient at least. The trajectories vary with
    the machine's rounding (measured: 1.5e-3 and 4.1e-2 here, under 1e-3 and 0.18 where this test
    was first written), the tenfold gap does not."""
    v, f = octahedron_sphere(3)
    g = mesh_graph(Meshes([v], [f]))
    ones = torch.ones(g.n_verts, 1, dtype=torch.float64)
    t0 = psi(laplacian_eigenpairs(g, 2)[1][:, 1], 1.5)
    kw = {"edge_penalty": "adaptive", "relaxation": 1.6}

    def final(balancing):
        return run(ADMMScheme(g, torch.tensor([1.5]), ones / ones.norm(), t0, residual_balancing=balancing, **kw),
                   max_iter=200, tol=0.0, progress=False).state

    def quotient(state):
        return float(transformed_rayleigh_quotient(g, state["t"], torch.tensor([1.5]))[0])

    fixed, guarded = final(False), final(True)
    monkeypatch.setattr("torchsurf.spectral.admm.BALANCE_UNSTABLE", float("inf"))
    unguarded = final(True)
    floor, kappa = float(guarded["floor"][0]), float(guarded["kappa"][0])
    assert kappa >= floor >= 0.25 and float(unguarded["floor"][0]) < 1e-3  # never raised above its start
    near, drift = abs(quotient(guarded) - quotient(fixed)), quotient(unguarded) - quotient(fixed)
    assert near < 5e-3 and drift > 10 * near
