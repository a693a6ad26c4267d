"""Linear osmosis on mesh graphs (thesis §5.5, spec ch. 7 §0): operator invariants, mass and
positivity over explicit steps, the closed-form steady state, the Dirichlet variant."""

import numpy as np
import pytest
import scipy.sparse
import torch

from torchsurf.errors import InputError, StabilityError
from torchsurf.ops import mesh_graph
from torchsurf.osmosis import (
    GraphOsmosis,
    evolve_graph,
    graph_steady_state,
    graph_theta,
)
from torchsurf.structures import Meshes, icosphere, torus


def batch():
    """Two meshes of different sizes (one graph each in the disjoint union)."""
    return Meshes([icosphere(2)[0], torus(12, 8)[0]], [icosphere(2)[1], torus(12, 8)[1]])


def fields(n, channels=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return 0.1 + torch.rand(n, channels, generator=g, dtype=torch.float64)


@pytest.fixture(scope="module", params=["uniform", "cotan", "kernel"])
def graph(request):
    return mesh_graph(batch(), request.param)


def closed_form(graph, u0, v):
    """``(mean(u0) / mean(v)) v`` per graph and channel (Prop. 5.5.3)."""
    vb = graph.vertex_batch
    n = len(graph)
    mu = torch.zeros(n, u0.shape[1], dtype=u0.dtype).index_add_(0, vb, u0)
    mv = torch.zeros(n, v.shape[1], dtype=v.dtype).index_add_(0, vb, v)
    return (mu / mv)[vb] * v


def test_operator_has_zero_column_sums_and_kills_the_reference(graph, device):
    g = graph.to(device)
    v = fields(g.n_verts).to(device)
    model = GraphOsmosis(g, graph_theta(g, v), 3)
    for ch in range(3):
        A = model.matrix(ch)
        assert np.abs(np.asarray(A.sum(0))).max() < 1e-12
        off = A - scipy.sparse.diags(A.diagonal())
        assert off.data.min() >= 0  # P2: canonical drift keeps off-diagonals non-negative
    assert float(model.apply(v).abs().max()) < 1e-12 * float(v.abs().max() * g.weights.max())
    # matrix-free and assembled products agree
    u = fields(g.n_verts, seed=1).to(device)
    Au = torch.stack([torch.from_numpy(model.matrix(c) @ u[:, c].cpu().numpy()) for c in range(3)], 1)
    assert torch.allclose(model.apply(u).cpu(), Au, atol=1e-12)


def test_explicit_keeps_mean_and_positivity_over_1000_steps(graph, device):
    g = graph.to(device)
    v, u0 = fields(g.n_verts).to(device), fields(g.n_verts, seed=2).to(device)
    theta = graph_theta(g, v)
    bound = 1.0 / float(GraphOsmosis(g, theta, 3).diagonal().abs().max())
    r = evolve_graph(g, u0, theta, tau=0.99 * bound, scheme="explicit", tol=0.0, max_steps=1000)
    assert r.iterations.tolist() == [1000, 1000]
    assert torch.allclose(r.mass, r.mass0, rtol=1e-12)
    assert float(r.u.min()) > 0
    with pytest.raises(StabilityError, match="stability bound"):
        evolve_graph(g, u0, theta, tau=1.01 * bound, scheme="explicit")


def test_implicit_steady_state_is_the_closed_form(graph, device):
    g = graph.to(device)
    v, u0 = fields(g.n_verts).to(device), fields(g.n_verts, seed=3).to(device)
    theta = graph_theta(g, v)
    r = evolve_graph(g, u0, theta, tau=1e4, tol=1e-10, max_steps=100)  # floor: cond(I - tau A) * eps
    assert r.converged.all()
    ref = closed_form(g, u0, v)
    assert float(((r.u - ref).abs() / ref).max()) < 1e-8
    assert torch.allclose(r.mass, r.mass0, rtol=1e-11)
    assert float(r.residual.max()) < 1e-8
    direct = graph_steady_state(g, u0, theta)
    assert float(((direct - ref).abs() / ref).max()) < 1e-10


def test_explicit_and_implicit_reach_the_same_steady_state():
    g = mesh_graph(Meshes(*icosphere(1)))
    v, u0 = fields(g.n_verts), fields(g.n_verts, seed=4)
    theta = graph_theta(g, v)
    bound = 1.0 / float(GraphOsmosis(g, theta, 3).diagonal().abs().max())
    exp = evolve_graph(g, u0, theta, tau=bound, scheme="explicit", tol=1e-14, max_steps=20000)
    imp = evolve_graph(g, u0, theta, tau=1e5, tol=1e-14)
    assert torch.allclose(exp.u, imp.u, rtol=1e-9)


def test_dirichlet_nodes_keep_their_values_and_match_the_direct_solve(device):
    g = mesh_graph(batch()).to(device)
    n = g.n_verts
    v, u0 = fields(n).to(device), fields(n, seed=5).to(device)
    fixed = torch.zeros(n, dtype=torch.bool, device=device)
    fixed[::7] = True
    theta = 0.5 * graph_theta(g, v)  # any |theta| <= 1
    r = evolve_graph(g, u0, theta, tau=1e6, tol=1e-14, max_steps=200, fixed=fixed)
    assert torch.equal(r.u[fixed], u0[fixed])
    direct = graph_steady_state(g, u0, theta, fixed)
    assert torch.allclose(r.u, direct, rtol=1e-9)
    assert float(r.residual.max()) < 1e-9
    # with the canonical drift and v on the fixed nodes, v itself is the steady state
    u_fixed = torch.where(fixed[:, None], v, u0)
    assert torch.allclose(graph_steady_state(g, u_fixed, graph_theta(g, v), fixed), v, rtol=1e-10)


def test_masked_drift_keeps_mass_and_positivity():
    g = mesh_graph(Meshes(*icosphere(2)))
    v, u0 = fields(g.n_verts), fields(g.n_verts, seed=6)
    theta = graph_theta(g, v) * (torch.arange(g.edges.shape[0]) % 3 != 0)
    r = evolve_graph(g, u0, theta, tau=10.0, tol=0.0, max_steps=20)
    assert torch.allclose(r.mass, r.mass0, rtol=1e-12) and float(r.u.min()) > 0


def test_bad_input_is_named():
    g = mesh_graph(Meshes(*icosphere(1)))
    n, M = g.n_verts, g.edges.shape[0]
    u = fields(n)
    with pytest.raises(InputError, match="must be > 0"):
        evolve_graph(g, u - 1.0, torch.zeros(M))
    with pytest.raises(InputError, match=r"\|theta\| <= 1"):
        evolve_graph(g, u, torch.full((M,), 1.5))
    with pytest.raises(InputError, match="graph nodes"):
        evolve_graph(g, u[:-1], torch.zeros(M))
    with pytest.raises(InputError, match="theta must be"):
        evolve_graph(g, u, torch.zeros(M + 1))
    with pytest.raises(InputError, match="tau"):
        evolve_graph(g, u, torch.zeros(M), tau=-1.0)
    with pytest.raises(InputError, match="bool node mask"):
        evolve_graph(g, u, torch.zeros(M), fixed=torch.zeros(n))
    with pytest.raises(InputError, match="Graphs batch"):
        evolve_graph(Meshes(*icosphere(1)), u, torch.zeros(M))
    with pytest.raises(InputError, match="non-finite"):
        graph_theta(g, u * float("nan"))
