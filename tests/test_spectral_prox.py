"""The M-ADMM edge prox against the one it replaced (``prox_oracle.old_edge_prox``: ~50 samples of
the stationarity curve and three 8-step Newton polishes per edge), on random inputs and on the
inputs an M-ADMM run hands it."""

import pytest
import torch
from prox_oracle import admm_prox_inputs, old_edge_prox

from torchsurf.spectral.prox import edge_energy, edge_prox


def energy(z, v1, v2, gamma, p):
    return edge_energy(*z, p, p / (p - 1)) + 0.5 * gamma * ((z[0] - v1) ** 2 + (z[1] - v2) ** 2)


@pytest.mark.parametrize("p", [1.2, 1.5, 1.8])
def test_prox_matches_the_old_prox_on_random_inputs(p, device):
    """Over 3000 inputs (|v| 0.01-2, gamma in {0.5, 5, 50, 160}): the new minimum is at most 1e-7
    above the old one (measured: 6e-9; over 2e4 inputs at p = 1.8 a basin the new sampling misses
    can cost up to 2e-4, so one such input is allowed up to 1e-3), and where the two energies agree
    to 1e-9 the minimisers agree to 1e-7 |v| (measured: 1e-8)."""
    gen = torch.Generator().manual_seed(int(p * 10))
    n = 3000
    mag = 10 ** (torch.rand(n, generator=gen, dtype=torch.float64) * 2.3 - 2)
    v1, v2 = (torch.randn(2, n, generator=gen, dtype=torch.float64) * mag).unbind()
    gamma = torch.tensor([0.5, 5.0, 50.0, 160.0], dtype=torch.float64)[torch.randint(4, (n,), generator=gen)]
    v1, v2, gamma = (x.to(device) for x in (v1, v2, gamma))
    pt = torch.full((n,), p, dtype=torch.float64, device=device)
    new, old = edge_prox(v1, v2, gamma, pt), old_edge_prox(v1, v2, gamma, pt)
    e_new, e_old = energy(new, v1, v2, gamma, pt), energy(old, v1, v2, gamma, pt)
    excess = (e_new - e_old) / e_old
    assert int((excess > 1e-7).sum()) <= 1 and float(excess.max()) < 1e-3
    same = excess.abs() < 1e-9
    dz = torch.maximum((new[0] - old[0]).abs(), (new[1] - old[1]).abs()) / torch.maximum(v1.abs(), v2.abs())
    assert float(dz[same].max()) < 1e-7


def test_prox_matches_the_old_prox_on_admm_inputs():
    """The inputs of M-ADMM iterations 1-26 (three lobes, 642 vertices, p = 1.2, warm start = the
    previous g2): new and old prox agree to 1e-7 max |v| on every edge (measured: 5e-9)."""
    _, cases = admm_prox_inputs(3, (1, 6, 11, 16, 21, 26))
    worst = 0.0
    for v1, v2, gamma, p, z0 in cases:
        new, old = edge_prox(v1, v2, gamma, p, z0), old_edge_prox(v1, v2, gamma, p, z0)
        scale = float(torch.maximum(v1.abs(), v2.abs()).max())
        worst = max(worst, max(float((a - b).abs().max()) for a, b in zip(new, old)) / scale)
    assert worst < 1e-7, worst
