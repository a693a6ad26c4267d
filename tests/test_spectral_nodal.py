"""Nodal-vertex descent (spectral/nodal.py): coordinate steps on R_p at the vertices that the
change of variables t = psi_p(f) pins near f = 0."""

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.spectral import (
    grid_graph,
    laplacian_eigenpairs,
    p_eigenpairs,
    p_rayleigh_quotient,
    psi,
)
from torchsurf.spectral.admm import ADMMScheme
from torchsurf.spectral.nodal import nodal_descent, nodal_step
from torchsurf.spectral.pgd import PGDScheme
from torchsurf.spectral.plaplacian import p_norm_p
from torchsurf.spectral.subspace import project_out


def vertex_terms(g, f, x, i, p, lam):
    """phi_i(x) and the eigen-residual at vertex i with the other values of f fixed."""
    e, w = g.edges, g.weights ** (p / 2)
    nb = torch.cat([e[e[:, 0] == i, 1], e[e[:, 1] == i, 0]])
    wn = torch.cat([w[e[:, 0] == i], w[e[:, 1] == i]])
    x = torch.tensor(x, dtype=torch.float64)
    d = x - f[nb]
    return float((wn * d.abs() ** p).sum() - lam * x.abs() ** p), float((wn * psi(d, p)).sum() - lam * psi(x, p))


def test_a_pinned_vertex_moves_to_its_residual_root_and_rp_drops_by_the_closed_form():
    """A linear field on a 9 x 9 grid, one vertex set to 0: only that vertex is nodal; it moves
    to a root of its eigen-residual, phi_i drops, and R_p(new) = R_p(old) + dphi / ||f_new||_p^p
    (E - lambda ||f||^p is 0 at lambda = R_p(old) and changes by dphi)."""
    p = 1.5
    g = grid_graph(9)
    x = torch.arange(81, dtype=torch.float64) % 9
    f = x - 3.7 + 0.05 * (torch.arange(81, dtype=torch.float64) // 9)
    i = 4 * 9 + 4  # f = 0.5: far from nodal until set to 0
    f[i] = 0.0
    pt = torch.tensor([p], dtype=torch.float64)
    new = nodal_descent(g, f, pt)
    assert torch.nonzero(new != f).flatten().tolist() == [i]
    lam = float(p_rayleigh_quotient(g, f, pt))
    phi_old, _ = vertex_terms(g, f, 0.0, i, p, lam)
    phi_new, residual = vertex_terms(g, f, float(new[i]), i, p, lam)
    assert abs(residual) < 1e-12 and phi_new < phi_old
    r_new = float(p_rayleigh_quotient(g, new, pt))
    assert r_new == pytest.approx(lam + (phi_new - phi_old) / float(p_norm_p(g, new, pt)), rel=1e-12)


def test_an_exact_p2_eigenvector_is_a_fixed_point():
    g = grid_graph(9, diagonal="parallel")
    f = laplacian_eigenpairs(g, 3)[1][:, 2]
    assert torch.equal(nodal_descent(g, f, torch.tensor([2.0], dtype=torch.float64)), f)


def test_nodal_step_keeps_the_constraints_and_only_improvements():
    """The stepped t stays orthogonal to the basis, and a graph whose R~_p would not drop keeps its t."""
    p = torch.tensor([1.5, 2.0], dtype=torch.float64)
    g = grid_graph(9).repeat(2)
    vecs = torch.cat([laplacian_eigenpairs(grid_graph(9), 2)[1]] * 2)
    basis = vecs[:, :1] / vecs[:, :1].norm() * 2 ** 0.5
    t = psi(vecs[:, 1], p[g.vertex_batch])
    t[int(t[:81].abs().argmax())] = 0.0  # graph 0 at p = 1.5: a pinned vertex; graph 1: an exact p = 2 eigenvector
    t = project_out(basis, t, g.vertex_batch, 2)
    new, better = nodal_step(g, t, p, basis)
    assert better.tolist() == [True, False]
    assert torch.equal(new[81:], t[81:])
    assert abs(float((basis[:81, 0] * new[:81]).sum())) < 1e-14


def test_nodal_descent_frees_the_vertices_pinned_at_zero():
    """11 x 11 square, p = 1.5, f3 from psi_p of the p = 2 f3 (zero at symmetric vertices), 600
    M-ADMM iterations: without the step f3 stays pinned (RMSR 1.3e-2, R_p 0.37275); with it,
    RMSR 4.7e-5 at the lower R_p 0.3713625. f2 is the same either way."""
    g = grid_graph(11, diagonal="parallel")
    kw = {"method": "admm", "init": "p2", "edge_penalty": "adaptive", "max_iter": 600, "tol": 0.0}
    off, on = (p_eigenpairs(g, 1.5, 3, nodal_every=n, **kw) for n in (0, 50))
    assert float(off.rmsr[0, 2]) > 1e-3 and float(on.rmsr[0, 2]) < 1e-4
    assert float(on.lam_rp[0, 2]) < float(off.lam_rp[0, 2]) - 1e-3
    assert float(on.lam_rp[0, 2]) == pytest.approx(0.3713625, abs=1e-6)
    assert float(on.lam_rp[0, 1]) == pytest.approx(float(off.lam_rp[0, 1]), abs=1e-10)


@pytest.mark.parametrize("bad", [-1, True, 2.5])
def test_bad_nodal_period_is_an_input_error(bad):
    g = grid_graph(5)
    ones = torch.ones(g.n_verts, 1, dtype=torch.float64) / 5
    t0 = torch.linspace(-1, 1, g.n_verts, dtype=torch.float64)
    for scheme in (ADMMScheme, PGDScheme):
        with pytest.raises(InputError, match="nodal_every"):
            scheme(g, torch.tensor([1.5]), ones, t0, nodal_every=bad)
    if bad == -1:
        with pytest.raises(InputError, match="nodal_every"):
            p_eigenpairs(g, 1.5, 2, nodal_every=bad)
