"""An accelerator gives the CPU's results: operators, topology, gradients through a direct solve,
a Gauss-Newton decode and a denoising run (one test per accelerator chosen by ``--device``;
skipped without one). The device-independent facts run on every device in the other files."""

import pytest
import torch

from torchsurf.descriptors import decode_mve, mean_value_encoding
from torchsurf.linalg import add_diagonal, solve, spmm
from torchsurf.ops import (angle_defect, cotmatrix, gradient_operator, laplacian, mean_curvature,
                           normal_jump_operator, stiffness_and_mass)
from torchsurf.structures import Meshes, grid, icosphere, torus


def _batch():
    a, b = icosphere(3), torus(24, 12)
    return Meshes([a[0], b[0]], [a[1], b[1]])


@pytest.mark.parametrize("op", [cotmatrix, lambda m: laplacian(m, "mean_value", "row"), gradient_operator,
                                normal_jump_operator, lambda m: stiffness_and_mass(m)[0]],
                         ids=["cot", "mean_value_row", "G", "D", "stiffness"])
def test_operators_match_cpu(op, accelerator):
    cpu = _batch()
    a, b = op(cpu), op(cpu.to(accelerator))
    assert b.device.type == accelerator
    assert torch.equal(a.indices(), b.indices().cpu())
    assert torch.allclose(a.values(), b.values().cpu(), atol=1e-12)


def test_curvature_and_topology_match_cpu(accelerator):
    cpu = _batch()
    gpu = cpu.to(accelerator)
    assert torch.allclose(mean_curvature(cpu), mean_curvature(gpu).cpu(), atol=1e-10)
    assert torch.allclose(angle_defect(cpu), angle_defect(gpu).cpu(), atol=1e-12)
    for name in ("edges", "edge_faces", "halfedge_slot", "components"):
        assert torch.equal(getattr(cpu.topology, name), getattr(gpu.topology, name).cpu()), name
    assert torch.equal(cpu.topology.one_rings[1], gpu.topology.one_rings[1].cpu())
    assert len(gpu.topology.boundary_loops) == 0 and gpu.reports[0].ok


def test_gradient_through_a_direct_solve_matches_cpu(accelerator):
    def grad(m):
        v = m.verts_packed().clone().requires_grad_()
        c, a = stiffness_and_mass(m.with_verts(v))
        x = solve(add_diagonal(c, a, 1e-2), a[:, None] * v)
        (spmm(c, x) ** 2).sum().backward()
        return v.grad

    cpu = _batch()
    g = grad(cpu.to(accelerator))
    assert g.device.type == accelerator
    assert torch.allclose(g.cpu(), grad(cpu), rtol=1e-9, atol=1e-12)


def test_gauss_newton_decode_matches_cpu(accelerator):
    v, f = grid(10, 10, jitter=0.3, seed=0, height=lambda x, y: 0.12 * torch.sin(7 * x) * torch.cos(5 * y))
    start = v + 0.02 * torch.randn(v.shape, generator=torch.Generator().manual_seed(1), dtype=v.dtype)

    def decode(device):
        m = Meshes(v, f, device=device)
        return decode_mve(mean_value_encoding(m), m, m.topology.is_boundary_vertex, m.verts_packed(),
                          init=start.to(device))

    cpu, gpu = decode("cpu"), decode(accelerator)
    assert gpu.verts.device.type == accelerator
    assert torch.equal(gpu.iterations, cpu.iterations)
    assert torch.allclose(gpu.verts.cpu(), cpu.verts, atol=1e-8)


def test_denoising_matches_cpu(accelerator):
    from torchsurf.restoration import add_noise, denoise, load_params
    from torchsurf.structures import box

    v, f = box(6)
    clean = Meshes([v, icosphere(2)[0]], [f, icosphere(2)[1]])
    noisy = clean.with_verts(add_noise(clean, 0.3, generator=torch.Generator().manual_seed(0)))
    params = load_params("denoise-gaussian", {"max_iter": 10})
    cpu = denoise(noisy, params).meshes.verts_packed()
    gpu = denoise(noisy.to(accelerator), params)
    assert gpu.meshes.verts_packed().device.type == accelerator
    assert torch.allclose(gpu.meshes.verts_packed().cpu(), cpu, atol=1e-8)
