"""Noise model (spec §4.1) and restoration metrics (spec §4.2, Hausdorff)."""

import math

import numpy as np
import pytest
import torch
from conftest import DATA

from torchsurf import Meshes, grid, icosphere, torus
from torchsurf.errors import InputError
from torchsurf.ops import edge_lengths, vertex_normals
from torchsurf.restoration.metrics import (
    SurfaceDistance,
    hausdorff,
    mean_normal_angle,
    msae,
    point_surface_distance,
    point_triangle_distance,
    vertex_error,
)
from torchsurf.restoration.noise import add_noise, noise_sigma

FANDISK = DATA / "denoising" / "Fandisk0.3"


def rotation(axis, theta):
    """(3, 3) rotation by ``theta`` about the unit vector ``axis`` (Rodrigues)."""
    k = torch.as_tensor(axis, dtype=torch.float64)
    k = k / k.norm()
    kx = torch.tensor([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]], dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


# ---- noise ----------------------------------------------------------------------------------
def test_normal_noise_has_std_sigma_along_the_vertex_normal():
    m = Meshes(*icosphere(5))  # 10242 vertices
    v = m.verts_packed()
    before = v.clone()
    noisy = add_noise(m, 0.3, "normal", torch.Generator().manual_seed(0))
    assert torch.equal(m.verts_packed(), before)  # input untouched
    d = noisy - v
    n = vertex_normals(v, m.faces_packed())
    assert torch.linalg.cross(d, n, dim=1).norm(dim=1).max() < 1e-15  # purely along the normal
    eta = (d * n).sum(1)
    sigma = 0.3 * edge_lengths(v, m.topology.edges).mean()
    assert torch.allclose(noise_sigma(m, 0.3), sigma.reshape(1), rtol=1e-14)
    # 10242 i.i.d. draws: std within ~3.5 standard errors (sigma / sqrt(2N) each), mean near 0
    assert abs(eta.std() / sigma - 1) < 0.025
    assert abs(eta.mean()) < 4 * sigma / math.sqrt(len(eta))


def test_random_direction_noise_is_isotropic():
    m = Meshes(*icosphere(5))
    v = m.verts_packed()
    d = add_noise(m, 0.3, "random", torch.Generator().manual_seed(1)) - v
    sigma = float(noise_sigma(m, 0.3))
    length = d.norm(dim=1)
    assert abs((length ** 2).mean().sqrt() / sigma - 1) < 0.03  # |d| = |eta|
    u = d / length[:, None]
    cos = (u * vertex_normals(v, m.faces_packed())).sum(1)
    # uniform on the sphere: E|cos| = 1/2, E[u] = 0, E[u u^T] = I / 3
    assert abs(cos.abs().mean() - 0.5) < 0.015
    assert u.mean(0).abs().max() < 0.03
    assert (u.T @ u / len(u) - torch.eye(3, dtype=torch.float64) / 3).abs().max() < 0.015


def test_noise_sigma_is_per_mesh_in_a_batch_of_different_sizes():
    parts = [icosphere(4, radius=1.0), icosphere(3, radius=3.0), torus(60, 30)]
    batch = Meshes([p[0] for p in parts], [p[1] for p in parts])
    alone = torch.cat([noise_sigma(Meshes(*p), 0.25) for p in parts])
    sigma = noise_sigma(batch, 0.25)
    assert torch.allclose(sigma, alone, rtol=1e-14)
    assert len(set(np.round(sigma.numpy(), 6))) == 3
    v = batch.verts_packed()
    eta = ((add_noise(batch, 0.25, generator=torch.Generator().manual_seed(2)) - v)
           * vertex_normals(v, batch.faces_packed())).sum(1)
    for b, seg in enumerate(torch.split(eta, batch.num_verts_per_mesh().tolist())):
        assert abs(seg.std() / sigma[b] - 1) < 4 / math.sqrt(2 * len(seg))
    per_mesh_gamma = noise_sigma(batch, [0.1, 0.2, 0.3])
    assert torch.allclose(per_mesh_gamma, alone / 0.25 * torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64))


def test_noise_is_reproducible_with_a_generator():
    m = Meshes(*icosphere(2))
    a = add_noise(m, 0.2, generator=torch.Generator().manual_seed(7))
    b = add_noise(m, 0.2, generator=torch.Generator().manual_seed(7))
    assert torch.equal(a, b)
    assert torch.equal(add_noise(m, 0.0), m.verts_packed())


@pytest.mark.parametrize("kwargs, match", [({"gamma": -0.1}, "gamma"), ({"gamma": float("nan")}, "gamma"),
                                           ({"gamma": [0.1, 0.2]}, "one per mesh"),
                                           ({"gamma": 0.1, "direction": "tangent"}, "direction")])
def test_noise_rejects_bad_arguments(kwargs, match):
    with pytest.raises(InputError, match=match):
        add_noise(Meshes(*icosphere(1)), **kwargs)


# ---- MSAE, mean angle, E_V ------------------------------------------------------------------
def two_meshes():
    parts = [icosphere(3), torus(30, 12)]
    return Meshes([p[0] for p in parts], [p[1] for p in parts])


def test_metrics_vanish_on_identical_meshes():
    m = two_meshes()
    v = m.verts_packed()
    assert msae(v, v.clone(), m).abs().max() < 1e-14
    assert mean_normal_angle(v, v.clone(), m).abs().max() < 1e-5  # arccos(1 - ulp) ~ 1e-8 rad
    assert torch.equal(vertex_error(v, v.clone(), m), torch.zeros(2, dtype=torch.float64))


def test_rotation_about_an_axis_orthogonal_to_all_normals_gives_msae_theta_squared():
    # z = h(x) only: every face normal lies in the xz-plane, so a rotation about y by theta
    # turns each of them by exactly theta
    ridge = grid(12, 9, height=lambda x, y: 0.3 * torch.sin(3 * x))
    flat = grid(6, 6, jitter=0.3)
    m = Meshes([ridge[0], flat[0]], [ridge[1], flat[1]])
    thetas = torch.tensor([0.1, 0.3], dtype=torch.float64)
    rotated = torch.cat([p @ rotation([0.0, 1.0, 0.0], float(t)).T for p, t in zip(m.verts_list(), thetas)])
    assert torch.allclose(msae(rotated, m.verts_packed(), m), thetas ** 2, rtol=1e-9)
    assert torch.allclose(mean_normal_angle(rotated, m.verts_packed(), m), torch.rad2deg(thetas), rtol=1e-9)


def test_msae_of_a_general_rotation_matches_the_closed_form():
    # a normal n rotated by theta about k turns by arccos(cos t + (1 - cos t) (n . k)^2)
    m = Meshes(*icosphere(3))
    k = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    k = k / k.norm()
    theta = 0.4
    rotated = m.verts_packed() @ rotation(k, theta).T
    n = torch.linalg.cross(*(m.verts_packed()[m.faces_packed()][:, i] - m.verts_packed()[m.faces_packed()][:, 0]
                             for i in (1, 2)), dim=1)
    cos = math.cos(theta) + (1 - math.cos(theta)) * ((n / n.norm(dim=1, keepdim=True)) @ k) ** 2
    expected = torch.arccos(cos.clamp(-1, 1))
    assert float(msae(rotated, m.verts_packed(), m)) == pytest.approx(float((expected ** 2).mean()), rel=1e-9)
    assert float(mean_normal_angle(rotated, m.verts_packed(), m)) == pytest.approx(
        math.degrees(float(expected.mean())), rel=1e-9)


def test_vertex_error_of_a_translation():
    m = two_meshes()
    t = torch.tensor([0.3, -0.4, 1.2], dtype=torch.float64)  # |t| = 1.3
    n_v = m.num_verts_per_mesh().double()
    expected = 1.3 * n_v.sqrt() / n_v  # Frobenius norm |t| sqrt(n_V), divided by n_V
    assert torch.allclose(vertex_error(m.verts_packed() + t, m.verts_packed(), m), expected, rtol=1e-14)


def test_metrics_reject_mismatched_shapes():
    m = two_meshes()
    v = m.verts_packed()
    with pytest.raises(InputError, match="verts_gt"):
        msae(v, v[:-1], m)
    with pytest.raises(InputError, match="Meshes"):
        vertex_error(v, v, v)


@pytest.mark.data
@pytest.mark.skipif(not FANDISK.is_dir(), reason=f"no shared pair under {FANDISK}")
def test_fandisk_input_metrics_match_the_peers_table():
    noisy = Meshes.load(FANDISK / "Noisy.obj")
    gt = Meshes.load(FANDISK / "Original.obj")
    assert torch.equal(noisy.faces_packed(), gt.faces_packed())
    v, vg = noisy.verts_packed(), gt.verts_packed()
    # denoising-peers.md, noisy input: 30.23 (x100 rad^2) / 28.42 deg / 0.000402
    assert float(msae(v, vg, gt)) == pytest.approx(0.3023, abs=5e-5)
    assert float(mean_normal_angle(v, vg, gt)) == pytest.approx(28.42, abs=5e-3)
    assert float(vertex_error(v, vg, gt)) == pytest.approx(4.02e-4, abs=5e-7)


# ---- point-to-triangle and Hausdorff --------------------------------------------------------
def test_point_triangle_distance_matches_trimesh_closest_point():
    trimesh = pytest.importorskip("trimesh")
    g = torch.Generator().manual_seed(3)
    tri = torch.randn(4000, 3, 3, dtype=torch.float64, generator=g)
    p = 2 * torch.randn(4000, 3, dtype=torch.float64, generator=g)
    ours = point_triangle_distance(p, tri[:, 0], tri[:, 1], tri[:, 2])
    closest = trimesh.triangles.closest_point(tri.numpy(), p.numpy())
    assert np.allclose(ours.numpy(), np.linalg.norm(closest - p.numpy(), axis=1), rtol=1e-9, atol=1e-12)


def test_point_triangle_distance_on_known_cases():
    a, b, c = (torch.tensor(x, dtype=torch.float64) for x in ([0, 0, 0], [1, 0, 0], [0, 1, 0]))
    p = torch.tensor([[0.2, 0.2, 0.5], [2, 0, 0], [0.5, -1, 0], [-1, -1, 1], [0.5, 0.5, 0]], dtype=torch.float64)
    expected = torch.tensor([0.5, 1, 1, math.sqrt(3), 0], dtype=torch.float64)
    assert torch.allclose(point_triangle_distance(p, a, b, c), expected, atol=1e-15)
    # a zero-area triangle is its segment
    seg = point_triangle_distance(torch.tensor([0.5, 1.0, 0.0], dtype=torch.float64), a, b, (a + b) / 2)
    assert float(seg) == pytest.approx(1.0, abs=1e-15)


def brute_force(points, verts, faces):
    t = verts[faces]
    return point_triangle_distance(points[:, None], t[None, :, 0], t[None, :, 1], t[None, :, 2]).min(1).values


def test_point_surface_distance_equals_brute_force():
    g = torch.Generator().manual_seed(4)
    v, f = icosphere(2)
    v = v * torch.tensor([1.0, 0.6, 0.3], dtype=torch.float64) + 0.05 * torch.randn(v.shape, generator=g,
                                                                                        dtype=torch.float64)
    v[0] *= 4  # a few long thin triangles: a large bounding radius
    # points near, inside and far from the surface (the far ones need many candidate rounds)
    points = torch.cat([0.6 * torch.randn(500, 3, generator=g, dtype=torch.float64),
                        10 * torch.randn(50, 3, generator=g, dtype=torch.float64)])
    assert torch.allclose(point_surface_distance(points, v, f), brute_force(points, v, f), rtol=0, atol=1e-14)


def test_hausdorff_of_concentric_spheres_is_the_radius_gap():
    a, b = Meshes(*icosphere(4, radius=1.0)), Meshes(*icosphere(4, radius=1.1))
    d = hausdorff(a, b, samples=2000)
    assert isinstance(d, SurfaceDistance)
    # both surfaces are inscribed polyhedra: the gap is 0.1 up to the sagitta (~ 4e-3 here)
    assert abs(float(d.max[0]) - 0.1) < 5e-3 and abs(float(d.mean[0]) - 0.1) < 5e-3


def test_hausdorff_of_a_mesh_with_itself_is_zero():
    m = Meshes(*torus(24, 10))
    d = hausdorff(m, m, samples=1000)
    assert float(d.max[0]) < 1e-12 and float(d.mean[0]) < 1e-12


def test_hausdorff_of_shifted_planes_is_the_shift():
    a = Meshes(*grid(9, 7, jitter=0.3))  # irregular triangulation of [0, 1]^2
    v, f = grid(5, 5)
    b = Meshes(v + torch.tensor([0.0, 0.0, 0.37], dtype=torch.float64), f)  # same square, other mesh
    d = hausdorff(a, b, samples=500)
    assert torch.allclose(d.max, torch.tensor([0.37], dtype=torch.float64), atol=1e-14)
    assert torch.allclose(d.mean, torch.tensor([0.37], dtype=torch.float64), atol=1e-14)


def test_hausdorff_one_sided_vertex_max_equals_brute_force_and_symmetric_is_the_max():
    g = torch.Generator().manual_seed(5)
    va, fa = icosphere(1)
    vb, fb = torus(12, 6, major=0.8, minor=0.4)
    va = va + 0.1 * torch.randn(va.shape, generator=g, dtype=torch.float64)
    a, b = Meshes(va, fa), Meshes(vb, fb)
    ab = hausdorff(a, b, symmetric=False, samples=0)
    expected = brute_force(va, vb, fb)
    assert float(ab.max[0]) == pytest.approx(float(expected.max()), abs=1e-14)
    assert float(ab.mean[0]) == pytest.approx(float(expected.mean()), abs=1e-14)
    ba = hausdorff(b, a, symmetric=False, samples=0)
    both = hausdorff(a, b, samples=0)
    assert float(both.max[0]) == max(float(ab.max[0]), float(ba.max[0]))
    assert float(both.mean[0]) == pytest.approx(0.5 * float(ab.mean[0] + ba.mean[0]), rel=1e-14)


def test_hausdorff_is_asymmetric_for_a_patch_of_a_plane():
    small = Meshes(*grid(5, 5, size=0.5))
    big = Meshes(*grid(9, 9, size=2.0))
    assert float(hausdorff(small, big, symmetric=False, samples=200).max[0]) < 1e-14
    far_corner = math.hypot(1.5, 1.5)  # corner (2, 2) of the big plane to the patch [0, 0.5]^2
    assert float(hausdorff(big, small, symmetric=False, samples=200).max[0]) == pytest.approx(far_corner, abs=1e-14)


def test_hausdorff_rejects_bad_arguments():
    m = Meshes(*icosphere(1))
    with pytest.raises(InputError, match="samples"):
        hausdorff(m, m, samples=-1)
    with pytest.raises(InputError, match="equal length"):
        hausdorff(m, two_meshes())
