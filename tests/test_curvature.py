import math

import pytest
import torch

from conftest import SHARED_MESHES
from torchsurf.ops import angle_defect, gaussian_curvature, mean_curvature, mean_curvature_normal, vertex_normals
from torchsurf.structures import Meshes, grid, icosphere, read_mesh, torus, uv_sphere


@pytest.mark.parametrize("radius", [0.5, 3.0])
def test_sphere_mean_curvature_within_one_percent(radius, device):
    m = Meshes(*icosphere(5, radius), device=device)
    h = mean_curvature(m)
    assert h.device == m.device
    assert (h - 1 / radius).abs().max() < 0.01 / radius
    k = mean_curvature_normal(m)
    n = vertex_normals(m.verts_packed(), m.faces_packed())
    # the mean-curvature normal points along the outward normal with length 2H
    assert ((k / k.norm(dim=1, keepdim=True)) * n).sum(1).min() > 1 - 1e-5


def test_sphere_gaussian_curvature(device):
    m = Meshes(*icosphere(5, 2.0), device=device)
    assert (gaussian_curvature(m) - 0.25).abs().max() < 0.01 * 0.25


@pytest.mark.parametrize("mesh", [icosphere(3), torus(30, 12), uv_sphere(12, 20)], ids=["sphere", "torus", "uv"])
def test_gauss_bonnet_closed(mesh, device):
    m = Meshes(*mesh, device=device)
    v, f = mesh
    chi = v.shape[0] - m.topology.n_edges + f.shape[0]
    assert abs(float(angle_defect(m).sum()) - 2 * math.pi * chi) < 1e-8


@pytest.mark.skipif(not SHARED_MESHES, reason="shared meshes absent")
@pytest.mark.data
@pytest.mark.parametrize("name", ["fandisk.obj", "homer.obj", "spot.obj"])
def test_gauss_bonnet_shared_closed_meshes(name, device):
    from conftest import MESH_DIR

    v, f = read_mesh(MESH_DIR / name)
    m = Meshes(v, f, device=device)
    chi = v.shape[0] - m.topology.n_edges + f.shape[0]
    assert chi == 2
    assert abs(float(angle_defect(m).sum()) - 2 * math.pi * chi) < 1e-8


def test_gauss_bonnet_with_boundary(device):
    # disk: sum of K_i A_i over interior + geodesic turning at the boundary = 2 pi chi = 2 pi
    m = Meshes(*grid(7, 7, jitter=0.3, height=lambda x, y: 0.3 * x * y), device=device)
    assert abs(float(angle_defect(m).sum()) - 2 * math.pi) < 1e-10


def test_torus_mean_curvature_matches_closed_form(device):
    major, minor = 1.0, 0.3
    m = Meshes(*torus(160, 64, major, minor), device=device)
    v = m.verts_packed()
    rho = torch.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)
    cos_s = (rho - major) / minor
    exact = (major + 2 * minor * cos_s) / (2 * minor * (major + minor * cos_s))
    assert (mean_curvature(m) - exact).abs().max() < 0.01 * exact.abs().max()


def test_boundary_vertices_are_nan_and_flat_is_zero(device):
    m = Meshes(*grid(6, 6, jitter=0.3), device=device)
    h = mean_curvature(m)
    b = m.topology.is_boundary_vertex
    assert torch.isnan(h[b]).all()
    assert h[~b].abs().max() < 1e-12


def test_curvature_gradcheck(device):
    v, f = (t.to(device) for t in icosphere(1))
    m = Meshes(v, f)
    x = v.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda p: mean_curvature(m.with_verts(p)), (x,), eps=1e-6, atol=1e-6)
    assert torch.autograd.gradcheck(lambda p: angle_defect(m.with_verts(p)), (x,), eps=1e-6, atol=1e-6)


def test_unreferenced_vertices_give_nan_curvature_and_zero_laplacian_rows(device):
    from torchsurf.ops import laplacian

    v, f = icosphere(2)
    v = torch.cat([v, torch.ones(1, 3, dtype=torch.float64)])  # vertex 162 is used by no face
    m = Meshes(v, f, device=device)
    assert torch.isnan(mean_curvature(m)[-1]) and torch.isnan(gaussian_curvature(m)[-1])
    assert torch.isfinite(mean_curvature(m)[:-1]).all() and torch.isfinite(gaussian_curvature(m)[:-1]).all()
    lap = laplacian(m, "cotan", "area").to_dense()
    assert torch.isfinite(lap).all() and (lap[-1] == 0).all()
