"""The smooth-edge weight of the energy and the energy stop rule of the restoration ADMM."""

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.restoration.admm import Problem, RestorationScheme
from torchsurf.restoration.energy import mc_penalty
from torchsurf.restoration.noise import add_noise
from torchsurf.restoration.params import RestorationParams, load_params
from torchsurf.restoration.pipeline import restore
from torchsurf.structures import Meshes, icosphere


def noisy_sphere(level=3, gamma=0.3, seed=0) -> Meshes:
    m = Meshes(*icosphere(level))
    return m.with_verts(add_noise(m, gamma, generator=torch.Generator().manual_seed(seed)))


def scheme_for(m: Meshes, **params) -> RestorationScheme:
    v = m.verts_packed()
    problem = Problem(m, v, torch.ones(v.shape[0], dtype=v.dtype), torch.full((m.topology.n_edges,), -1))
    return RestorationScheme(problem, [RestorationParams(**params)])


@pytest.mark.parametrize("w", [1.0, 4.0])
def test_t_step_minimises_its_objective_on_smooth_and_sharp_edges(w):
    """t = argmin w|t|² (smooth) or phi(|t|) (sharp) + beta1/2 |t - DN - rho1/beta1|², by perturbation."""
    s = scheme_for(noisy_sphere(1), smooth_weight=w, a=1.5, eps=1.2)
    g = torch.Generator().manual_seed(1)
    n_e = s.edges.shape[0]
    DN, rho1 = (torch.randn(3, n_e, generator=g, dtype=torch.float64) * 0.5 for _ in range(2))
    sharp = torch.arange(n_e) % 2 == 0
    t = s.t_step(DN, rho1, sharp)
    b1 = s.beta1

    def objective(t):
        norm = t.norm(dim=0)
        reg = torch.where(sharp, mc_penalty(norm, s.a), w * norm ** 2)
        return reg + b1 / 2 * ((t - DN - rho1 / b1) ** 2).sum(0)

    best = objective(t)
    for _ in range(20):
        assert bool((objective(t + 1e-3 * torch.randn(t.shape, generator=g, dtype=t.dtype)) >= best - 1e-12).all())


def test_energy_is_affine_in_the_smooth_weight_with_slope_the_smooth_edges_squared_jumps():
    m = noisy_sphere(2)
    schemes = {w: scheme_for(m, threshold=10.0, smooth_weight=w) for w in (1.0, 2.0, 4.0)}
    state = schemes[1.0].init()
    sharp = state["sharp"]
    assert 0 < int(sharp.sum()) < sharp.numel()
    v, n = state["verts"].t().contiguous(), state["normals"].t().contiguous()
    e = {w: float(s._energy(v, n, state["lengths"], sharp)) for w, s in schemes.items()}
    jump = schemes[1.0].jump.with_lengths(state["lengths"]).apply(n)
    smooth_sq = float((jump ** 2).sum(0)[~sharp].sum())
    assert e[2.0] - e[1.0] == pytest.approx(smooth_sq, rel=1e-10)
    assert e[4.0] - e[2.0] == pytest.approx(2 * smooth_sq, rel=1e-10)


def test_energy_stop_rule_residual_is_the_windowed_energy_fall_and_stops_a_run():
    m = noisy_sphere(3)
    p = load_params("denoise-gaussian").replace(stop_rule="energy", energy_window=5, tol=2e-3, max_iter=300)
    result = restore(m, p)
    rep = result.report()["meshes"][0]
    energies, residual = [rep["energy_initial"]] + rep["energy"], rep["residual"]
    assert rep["converged"] and rep["iterations"] < 300
    assert residual[:4] == [1.0] * 4  # fewer than 5 iterations done
    for k in range(5, len(energies)):
        expected = abs(energies[k - 5] - energies[k]) / (5 * abs(energies[k]))
        assert residual[k - 1] == pytest.approx(expected, rel=1e-9)
    assert residual[-1] < 2e-3 <= min(residual[:-1])


def test_rule_parameters_are_checked():
    with pytest.raises(InputError, match="stop_rule"):
        RestorationParams(stop_rule="fixed")
    with pytest.raises(InputError, match="energy_window"):
        RestorationParams(energy_window=0)
    with pytest.raises(InputError, match="smooth_weight"):
        RestorationParams(smooth_weight=0.0)
    with pytest.raises(InputError, match="fold_margin"):
        RestorationParams(fold_margin=1.5)
