"""The operators give the same results on CUDA as on the CPU (skipped without a GPU)."""

import pytest
import torch

from torchsurf.linalg import add_diagonal, solve, spmm
from torchsurf.ops import (angle_defect, cotmatrix, gradient_operator, laplacian, mean_curvature,
                           normal_jump_operator, stiffness_and_mass, vertex_normals)
from torchsurf.structures import Meshes, icosphere, torus

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


def _batch():
    a, b = icosphere(3), torus(24, 12)
    return Meshes([a[0], b[0]], [a[1], b[1]])


@pytest.mark.parametrize("op", [cotmatrix, lambda m: laplacian(m, "mean_value", "row"), gradient_operator,
                                normal_jump_operator, lambda m: stiffness_and_mass(m)[0]])
def test_operators_match_cpu(op):
    cpu = _batch()
    gpu = cpu.to("cuda")
    a, b = op(cpu), op(gpu)
    assert b.device.type == "cuda"
    assert torch.equal(a.indices(), b.indices().cpu())
    assert torch.allclose(a.values(), b.values().cpu(), atol=1e-12)


def test_curvature_and_topology_on_cuda():
    cpu = _batch()
    gpu = cpu.to("cuda")
    assert torch.allclose(mean_curvature(cpu), mean_curvature(gpu).cpu(), atol=1e-10)
    assert torch.allclose(angle_defect(cpu), angle_defect(gpu).cpu(), atol=1e-12)
    assert torch.equal(cpu.topology.edges, gpu.topology.edges.cpu())
    assert torch.equal(cpu.topology.one_rings[1], gpu.topology.one_rings[1].cpu())
    assert len(gpu.topology.boundary_loops) == 0 and gpu.reports[0].ok


def test_gradients_and_solve_on_cuda():
    m = _batch().to("cuda")
    v = m.verts_packed().clone().requires_grad_()
    mv = m.with_verts(v)
    c, a = stiffness_and_mass(mv)
    x = solve(add_diagonal(c, a, 1e-2), a[:, None] * v)
    (spmm(c, x) ** 2).sum().backward()
    assert v.grad.device.type == "cuda" and bool(v.grad.isfinite().all())
    n = vertex_normals(v.detach(), m.faces_packed())
    assert n.device.type == "cuda"


def test_denoising_on_cuda_matches_cpu():
    from torchsurf.restoration import add_noise, denoise, load_params
    from torchsurf.structures import box

    v, f = box(6)
    clean = Meshes([v, icosphere(2)[0]], [f, icosphere(2)[1]])
    noisy = clean.with_verts(add_noise(clean, 0.3, generator=torch.Generator().manual_seed(0)))
    params = load_params("denoise-gaussian", {"max_iter": 10})
    cpu = denoise(noisy, params).meshes.verts_packed()
    gpu = denoise(noisy.to("cuda"), params)
    assert gpu.meshes.verts_packed().device.type == "cuda"
    assert torch.allclose(gpu.meshes.verts_packed().cpu(), cpu, atol=1e-8)
