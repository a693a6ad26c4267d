"""Classic denoising baselines: Taubin lambda|mu smoothing and bilateral normal filtering."""

import time

import pytest
import torch
from conftest import DATA

from torchsurf import Meshes, grid, icosphere, torus
from torchsurf.errors import InputError
from torchsurf.ops import dihedral_angles, face_normals, vertex_normals
from torchsurf.restoration.baselines import (
    bilateral_normal_filtering,
    face_neighbour_pairs,
    taubin_smoothing,
    update_vertices,
)
from torchsurf.restoration.metrics import mean_normal_angle, msae, vertex_error
from torchsurf.restoration.noise import add_noise

FANDISK = DATA / "denoising" / "Fandisk0.3"
BNF_FANDISK_CPP = 1.61e-2  # denoising-peers.md: GuidedDenoising C++ BNF, default parameters (rad^2)


def seeded(seed):
    return torch.Generator().manual_seed(seed)


def volume(verts, faces):
    p = verts[faces]
    return float((torch.linalg.cross(p[:, 0], p[:, 1], dim=1) * p[:, 2]).sum() / 6)


def cube(levels=4):
    """Closed cube [-1, 1]^3, each face split and midpoint-subdivided ``levels`` times."""
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.box(extents=(2, 2, 2))
    for _ in range(levels):
        m = m.subdivide()
    return Meshes(torch.as_tensor(m.vertices), torch.as_tensor(m.faces))


def cube_edge_mask(meshes):
    """(E,) bool: mesh edges along the 12 edges of the cube (both ends on the same two face planes)."""
    on_plane = meshes.verts_packed()[meshes.topology.edges].abs() > 1 - 1e-9  # (E, 2 ends, 3)
    return (on_plane[:, 0] & on_plane[:, 1]).sum(1) >= 2


# ---- Taubin ---------------------------------------------------------------------------------
def test_taubin_keeps_a_plane_flat_and_flattens_a_noisy_one():
    v, f = grid(12, 12, jitter=0.3)
    plane = Meshes(v, f)
    out = taubin_smoothing(plane, 20)
    assert torch.equal(out[:, 2], torch.zeros_like(out[:, 2]))  # z stays 0: a linear filter of zeros
    noisy = v.clone()
    noisy[:, 2] = 0.02 * torch.randn(len(v), generator=seeded(0), dtype=torch.float64)
    assert taubin_smoothing(plane.with_verts(noisy), 10)[:, 2].std() < noisy[:, 2].std() / 2  # measured / 2.5


def test_taubin_barely_shrinks_a_sphere_unlike_laplacian_smoothing():
    m = Meshes(*icosphere(3))
    f = m.faces_packed()
    v0 = volume(m.verts_packed(), f)
    taubin = volume(taubin_smoothing(m, 10), f) / v0 - 1
    laplace = volume(taubin_smoothing(m, 10, mu=0.0), f) / v0 - 1  # mu = 0: lambda steps only
    assert abs(taubin) < 0.02 and laplace < -0.1  # measured +0.9 % vs -15.7 %
    assert abs(taubin) < abs(laplace) / 10


def test_taubin_denoises_a_noisy_sphere():
    m = Meshes(*icosphere(4))
    noisy = m.with_verts(add_noise(m, 0.3, generator=seeded(1)))
    out = taubin_smoothing(noisy, 10)
    v = m.verts_packed()
    assert msae(out, v, m) < msae(noisy.verts_packed(), v, m) / 3
    assert vertex_error(out, v, m) < vertex_error(noisy.verts_packed(), v, m)


@pytest.mark.parametrize("weights", ["uniform", "cotan"])
def test_taubin_batched_equals_per_mesh(weights):
    parts = [icosphere(2), torus(16, 8), grid(6, 5, jitter=0.3)]
    batch = Meshes([p[0] for p in parts], [p[1] for p in parts])
    noisy = batch.with_verts(add_noise(batch, 0.2, generator=seeded(2)))
    before = noisy.verts_packed().clone()
    out = taubin_smoothing(noisy, 5, weights=weights)
    assert torch.equal(noisy.verts_packed(), before)
    alone = torch.cat([taubin_smoothing(noisy[b], 5, weights=weights) for b in range(len(parts))])
    assert torch.allclose(out, alone, rtol=0, atol=1e-13)
    assert torch.equal(taubin_smoothing(noisy, 0), before)


@pytest.mark.parametrize("kwargs, match", [({"lam": 0.0}, "lam"), ({"mu": 0.2}, "mu"), ({"iterations": -1}, "iterations"),
                                           ({"weights": "heat"}, "weights")])
def test_taubin_rejects_bad_arguments(kwargs, match):
    with pytest.raises(InputError, match=match):
        taubin_smoothing(Meshes(*icosphere(1)), **kwargs)


# ---- bilateral normal filtering -------------------------------------------------------------
def brute_force_neighbours(faces, by_edge):
    rows = [set(map(int, f)) for f in faces]
    need = 2 if by_edge else 1
    return {(i, j) for i, a in enumerate(rows) for j, b in enumerate(rows) if i != j and len(a & b) >= need}


@pytest.mark.parametrize("neighbours", ["vertex", "edge"])
def test_face_neighbour_pairs_match_brute_force(neighbours):
    parts = [icosphere(1), grid(4, 4)]
    m = Meshes([p[0] for p in parts], [p[1] for p in parts])
    i, j = face_neighbour_pairs(m, neighbours)
    assert set(zip(i.tolist(), j.tolist())) == brute_force_neighbours(m.faces_packed(), neighbours == "edge")
    assert torch.equal(m.face_batch[i], m.face_batch[j])  # never across meshes


def test_bnf_denoises_a_cube_and_keeps_its_edges_sharp():
    c = cube()
    v = c.verts_packed()
    noisy = c.with_verts(add_noise(c, 0.2, "normal", seeded(0)))
    out = bilateral_normal_filtering(noisy)
    before, after = float(msae(noisy.verts_packed(), v, c)), float(msae(out, v, c))
    assert after < before / 10  # measured 0.155 -> 0.0037
    edge = cube_edge_mask(c)
    assert int(edge.sum()) == 12 * 16
    dihedral = torch.rad2deg(dihedral_angles(out, c.topology))
    # the 90-degree creases survive (median 88.9, 98 % above 60; the noisy input has 81 %)
    # while the flat parts flatten (median 0.37 degrees, input 17)
    assert abs(float(dihedral[edge].median()) - 90) < 3 and float((dihedral[edge] > 60).double().mean()) > 0.95
    assert float(dihedral[~edge].median()) < 1
    # contrast: isotropic Taubin smoothing rounds the same creases off (median 48.6)
    rounded = torch.rad2deg(dihedral_angles(taubin_smoothing(noisy), c.topology))
    assert float(rounded[edge].median()) < 60


def test_bnf_batched_equals_per_mesh_and_leaves_inputs_alone():
    parts = [(cube(3).verts_packed(), cube(3).faces_packed()), icosphere(3), grid(8, 8, jitter=0.3)]
    batch = Meshes([p[0] for p in parts], [p[1] for p in parts])
    noisy = batch.with_verts(add_noise(batch, 0.25, generator=seeded(3)))
    before = noisy.verts_packed().clone()
    for neighbours in ("vertex", "edge"):
        out = bilateral_normal_filtering(noisy, neighbours=neighbours)
        alone = torch.cat([bilateral_normal_filtering(noisy[b], neighbours=neighbours) for b in range(len(parts))])
        assert torch.allclose(out, alone, rtol=0, atol=1e-13)
    assert torch.equal(noisy.verts_packed(), before)


def test_bnf_keeps_boundary_vertices_fixed_by_default():
    plane = Meshes(*grid(10, 10, jitter=0.3))
    noisy = plane.with_verts(add_noise(plane, 0.3, "random", seeded(4)))
    boundary = plane.topology.is_boundary_vertex
    out = bilateral_normal_filtering(noisy)
    assert torch.equal(out[boundary], noisy.verts_packed()[boundary])
    assert not torch.equal(bilateral_normal_filtering(noisy, fixed_boundary=False)[boundary],
                           noisy.verts_packed()[boundary])


def test_vertex_update_with_true_normals_keeps_the_clean_sphere():
    m = Meshes(*icosphere(3))
    out = update_vertices(m, face_normals(m.verts_packed(), m.faces_packed()), 10)
    # each vertex already lies on the planes of its faces: the update is a fixed point
    assert (out - m.verts_packed()).abs().max() < 1e-14
    assert vertex_normals(out, m.faces_packed()).isfinite().all()


@pytest.mark.parametrize("kwargs, match", [({"neighbours": "face"}, "neighbours"), ({"sigma_r": -1.0}, "sigma_r"),
                                           ({"sigma_s": [1.0, 2.0]}, "sigma_s"),
                                           ({"normal_iterations": 1.5}, "normal iterations")])
def test_bnf_rejects_bad_arguments(kwargs, match):
    with pytest.raises(InputError, match=match):
        bilateral_normal_filtering(Meshes(*icosphere(1)), **kwargs)


@pytest.mark.data
@pytest.mark.skipif(not FANDISK.is_dir(), reason=f"no shared pair under {FANDISK}")
def test_bnf_on_fandisk_matches_the_cpp_implementation():
    noisy = Meshes.load(FANDISK / "Noisy.obj")
    gt = Meshes.load(FANDISK / "Original.obj")
    start = time.perf_counter()
    out = bilateral_normal_filtering(noisy)
    seconds = time.perf_counter() - start
    vg = gt.verts_packed()
    err = float(msae(out, vg, gt))
    print(f"BNF Fandisk0.3: MSAE {err:.5f} rad^2, mean angle {float(mean_normal_angle(out, vg, gt)):.3f} deg, "
          f"E_V {float(vertex_error(out, vg, gt)):.3e}, {seconds:.2f} s")
    # measured 0.016124 / 3.494 deg / 1.462e-4 against the C++ 0.0161 / 3.49 deg / 1.46e-4
    assert 0.8 * BNF_FANDISK_CPP < err < 1.5 * BNF_FANDISK_CPP
    assert float(vertex_error(out, vg, gt)) == pytest.approx(1.46e-4, rel=0.05)
