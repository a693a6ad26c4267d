"""Mesh cloning via osmosis (thesis Algorithm 5, spec ch. 7 §1): S1-S3, the osmosis fields,
stitching, the identity and bump acceptance cases, bad input and the CLI."""

import json
import math

import numpy as np
import pytest
import torch

from torchsurf.cli import main
from torchsurf.errors import InputError, MeshError
from torchsurf.meshosmosis import CloneParams, clone_mesh, load_clone_params
from torchsurf.meshosmosis.clone_align import align_patch, default_pair
from torchsurf.meshosmosis.clone_fields import (
    EXT,
    INT,
    TR,
    clone_theta,
    partition,
    positivity_offset,
    ring_distance,
)
from torchsurf.meshosmosis.clone_mix import locate_points, mixed_triangulation
from torchsurf.meshosmosis.clone_square import SQUARE, square_boundary, square_map
from torchsurf.osmosis.drift import canonical_theta
from torchsurf.structures.meshes import Meshes
from torchsurf.structures.primitives import grid, icosphere
from torchsurf.texture.param import fixed_boundary_map, signed_areas
from torchsurf.texture.region import extract_region

BUMP = 0.25


def bump_patch(n=27):
    """A plane with a Gaussian bump of height ``BUMP``, cut to the round disk ``r < 0.5``."""
    v, f = grid(n, n, height=lambda x, y: BUMP * torch.exp(-((x - .5) ** 2 + (y - .5) ** 2) / (2 * 0.1 ** 2)))
    keep = ((v[:, :2] - 0.5).norm(dim=1) < 0.5)[f].all(1)
    return Meshes(v, f[keep], validate=False).drop_unreferenced()


@pytest.fixture(scope="module")
def wavy():
    v, f = grid(30, 30, jitter=0.2, height=lambda x, y: 0.1 * torch.sin(3 * x) * y)
    return Meshes(v, f), (v[:, :2] - 0.5).norm(dim=1) < 0.35


@pytest.fixture(scope="module")
def sphere():
    v, f = icosphere(3)
    return Meshes(v, f), v[:, 2] > math.cos(0.7)


def local_disk(mesh):
    return mesh.verts_packed(), mesh.faces_packed(), mesh.topology.boundary_loops[0]


# ---- S1 ------------------------------------------------------------------------------------
def test_alignment_undoes_a_similarity(wavy):
    mesh, _ = wavy
    v, f, loop = local_disk(mesh)
    q, _ = torch.linalg.qr(torch.randn(3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1)))
    q = q * torch.det(q)  # a proper rotation
    moved = 2.5 * v @ q.T + torch.tensor([3.0, -1.0, 7.0], dtype=torch.float64)
    a = align_patch(v, f, loop, moved, f, loop)
    assert a.scale == pytest.approx(1 / 2.5, rel=1e-12)
    assert torch.allclose(a.apply(moved), v, atol=1e-12)


# ---- S2 ------------------------------------------------------------------------------------
def test_square_map_pins_corners_and_has_no_flips(sphere):
    mesh, roi = sphere
    cap = extract_region(mesh, vertex_mask=roi)
    local = torch.full((roi.shape[0],), -1)
    local[cap.vertices] = torch.arange(cap.vertices.numel())
    cap_disk = (mesh.verts_packed()[cap.vertices], local[mesh.faces_packed()[cap.faces]], local[cap.loop])
    for v, f, loop in (local_disk(Meshes(*grid(9, 9, jitter=0.3))), cap_disk):
        sm = square_map(v, f, loop)
        assert torch.equal(sm.uv[sm.corners], SQUARE)
        assert sm.corners[0] == loop[0]
        assert bool((signed_areas(sm.uv, sm.faces) > 0).all())
        on_side = torch.stack([sm.uv[loop, 0], 1 - sm.uv[loop, 0], sm.uv[loop, 1], 1 - sm.uv[loop, 1]]).abs().min(0)
        assert float(on_side.values.max()) == 0.0


def test_square_boundary_spreads_by_arc_length():
    t = torch.arange(16, dtype=torch.float64) * (2 * math.pi / 16)
    uv, corners = square_boundary(torch.stack([t.cos(), t.sin(), 0 * t], 1))
    assert corners.tolist() == [0, 4, 8, 12]
    assert torch.allclose(uv[:5, 0], torch.linspace(0, 1, 5, dtype=torch.float64)) and float(uv[:5, 1].abs().max()) == 0


def test_flat_boundary_triangles_are_split():
    v, f, loop = local_disk(Meshes(*grid(6, 6)))
    loop = loop.roll(-2)  # corners of the square fall mid-side: the grid's two corner ears become flat
    sm = square_map(v, f, loop)
    assert sm.n_split == 2 and sm.verts.shape[0] == v.shape[0] + 2
    assert bool((signed_areas(sm.uv, sm.faces) > 0).all())


def test_cotan_flip_falls_back_to_mean_value():
    v, f = grid(8, 8, jitter=0.49, seed=3)
    v[:, 1] *= 0.15  # squashed: obtuse triangles with negative cotangent weights
    loop = Meshes(v, f).topology.boundary_loops[0]
    raw = fixed_boundary_map(v, f, loop, square_boundary(v[loop])[0], "cotan")
    assert bool((signed_areas(raw, f) < 0).any())
    sm = square_map(v, f, loop)
    assert sm.weights == "mean_value" and bool((signed_areas(sm.uv, sm.faces) > 0).all())


# ---- S3 ------------------------------------------------------------------------------------
def test_mixed_triangulation_cases_and_count():
    # P: a 5x5 grid, ROI: a 9x9 grid of the same square: ROI points on P vertices (merged),
    # on P's diagonals and inner edges (2 x (1->2)), on its boundary edges (1->2)
    p = square_map(*local_disk(Meshes(*grid(5, 5))))
    r = square_map(*local_disk(Meshes(*grid(9, 9))))
    mix = mixed_triangulation(p.uv, p.faces, r.uv)
    c = mix.counts
    assert (c["merged"], c["boundary_edge"], c["interior_edge"], c["interior"]) == (25, 16, 40, 0)
    assert mix.faces.shape[0] == 32 + 2 * 40 + 16 == mix.expected_faces
    assert bool((signed_areas(mix.uv, mix.faces) > 0).all())
    assert sorted(mix.roi_id[mix.roi_id >= 0].tolist()) == list(range(81))
    # jittered meshes: strictly interior inserts; total area stays 1
    p = square_map(*local_disk(Meshes(*grid(7, 7, jitter=0.3, seed=1))))
    r = square_map(*local_disk(Meshes(*grid(10, 10, jitter=0.3, seed=2))))
    mix = mixed_triangulation(p.uv, p.faces, r.uv)
    c = mix.counts
    assert c["interior"] > 0 and c["merged"] >= 4
    assert mix.faces.shape[0] == p.faces.shape[0] + 2 * c["interior"] + 2 * c["interior_edge"] + c["boundary_edge"]
    area = signed_areas(mix.uv, mix.faces)
    assert bool((area > 0).all()) and float(area.sum()) == pytest.approx(1.0, abs=1e-12)
    # point location: barycentric coordinates >= 0 that reproduce the points
    face, bary = locate_points(mix.uv, p.uv, p.faces)
    assert bool((bary >= 0).all())
    assert torch.allclose((bary[:, :, None] * p.uv[p.faces[face]]).sum(1), mix.uv, atol=1e-12)


# ---- fields --------------------------------------------------------------------------------
def test_ring_distance_and_partition():
    n = 9
    _, f = grid(n, n)
    i, j = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    expected = torch.minimum(torch.minimum(i, j), torch.minimum(n - 1 - i, n - 1 - j)).reshape(-1)
    rings = ring_distance(f, n * n)
    assert torch.equal(rings, expected)
    classes = partition(rings, 1, 2)
    assert torch.equal(classes == EXT, rings == 0) and torch.equal(classes == TR, (rings >= 1) & (rings <= 2))
    assert torch.equal(classes == INT, rings >= 3)
    with pytest.raises(InputError, match="n_tr"):
        partition(rings, 2, 0)


def test_drift_is_antisymmetric_bounded_and_canonical_per_class():
    v, f = grid(9, 9)
    mesh = Meshes(v, f)
    edges = mesh.topology.edges.T
    classes = partition(ring_distance(f, 81), 2, 2)
    g = torch.Generator().manual_seed(0)
    u_roi, u_p = 0.1 + torch.rand(81, 3, generator=g, dtype=torch.float64), 1e-3 + torch.rand(81, 3, generator=g,
                                                                                                  dtype=torch.float64)
    theta = clone_theta(u_roi, u_p, classes, edges)
    assert torch.allclose(clone_theta(u_roi, u_p, classes, edges.flip(0)), -theta, atol=0)
    assert float(theta.abs().max()) < 1
    cp, cq = classes[edges[0]], classes[edges[1]]
    ext, inner = (cp == EXT) & (cq == EXT), (cp == INT) & (cq == INT)
    assert torch.equal(theta[:, ext], canonical_theta(u_roi.T, edges)[:, ext])
    assert torch.equal(theta[:, inner], canonical_theta(u_p.T, edges)[:, inner])
    band = ~ext & ~inner
    assert bool(band.any()) and not bool(((cp == EXT) & (cq == INT)).any())
    assert torch.allclose(theta[:, band], 0.5 * (canonical_theta(u_roi.T, edges) + canonical_theta(u_p.T, edges))[:, band])


def test_positivity_offset():
    pts = torch.tensor([[-1.0, 2.0, 0.0], [3.0, 4.0, 1.0]], dtype=torch.float64)
    assert torch.allclose(positivity_offset(pts, "min", 0.5), torch.tensor([-3.0, 0.0, -2.0], dtype=torch.float64))
    assert positivity_offset(pts, "auto", 0.5)[1] == 0
    with pytest.raises(InputError, match="offset='none'"):
        positivity_offset(pts, "none")


# ---- acceptance 1: identity -------------------------------------------------------------------
@pytest.mark.parametrize("boundary", ["dirichlet", "neumann"])
def test_clone_onto_itself_is_the_identity(wavy, boundary):
    mesh, roi = wavy
    shifted = Meshes(mesh.verts_packed() - 5.0, mesh.faces_packed())  # negative data: the offset handles it
    r = clone_mesh(shifted, roi, shifted, roi, boundary=boundary)
    out = r.mesh
    assert out.verts_packed().shape == mesh.verts_packed().shape
    assert float((out.verts_packed() - shifted.verts_packed()).abs().max()) < 1e-6
    def oriented(faces):  # each face rotated to start at its smallest id: orientation kept
        return sorted(tuple(t[t.index(min(t)):] + t[:t.index(min(t))]) for t in faces.tolist())

    assert oriented(out.faces_packed()) == oriented(mesh.faces_packed())
    assert r.info["c"] == pytest.approx(1.0, abs=1e-12) and r.info["seam_gap"] < 1e-12


def test_clone_from_a_moved_copy_is_the_identity(wavy):
    mesh, roi = wavy
    q = torch.linalg.matrix_exp(torch.tensor([[0, -0.7, 0.2], [0.7, 0, -0.4], [-0.2, 0.4, 0]], dtype=torch.float64))
    moved = Meshes(3.0 * mesh.verts_packed() @ q.T + 2.0, mesh.faces_packed())
    r = clone_mesh(mesh, roi, moved, roi, pairs="first")  # S1 undoes the similarity, the ids pair the loops
    assert r.info["scale"] == pytest.approx(1 / 3, rel=1e-12)
    assert float((r.mesh.verts_packed() - mesh.verts_packed()).abs().max()) < 1e-6


def test_default_pair_is_furthest_along_the_direction():
    v, f, loop = local_disk(Meshes(*grid(7, 7, jitter=0.3)))
    d = torch.tensor([0.3, 1.0, 0.0], dtype=torch.float64)
    v1, v2 = default_pair(v, f, loop, d.tolist())
    assert int(v1) == int(loop[int(((v[loop] - v.mean(0)) @ d).argmax())])
    k = loop.tolist().index(v1)
    assert v2 == int(loop[(k + 1) % loop.numel()])


# ---- acceptance 2: bump onto a flat and a spherical ROI ----------------------------------------
def _bump_height(r, up):
    x = r.mesh.verts_packed()[r.node_ids[r.classes == INT]] @ up
    return float(x.max() - x.min()) / (BUMP * r.info["scale"])


def test_clone_bump_onto_flat_roi():
    tv, tf = grid(25, 25, size=2.0)
    target = Meshes(tv, tf)
    roi = (tv[:, :2] - 1).norm(dim=1) < 0.6
    r = clone_mesh(target, roi, bump_patch())
    out = r.mesh
    assert r.info["seam_gap"] == 0.0 and r.info["converged"]
    assert len(out.topology.boundary_loops) == 1  # the outer border only: no crack, no T-junction
    assert int(out.topology.is_boundary_edge.sum()) == int(target.topology.is_boundary_edge.sum())
    inner = torch.zeros(tv.shape[0], dtype=torch.bool)
    inner[extract_region(target, vertex_mask=roi).interior] = True
    assert torch.equal(out.verts_packed()[:tv.shape[0]][~inner], tv[~inner])  # M1 \ ROI (and dROI) stay put
    assert 0.95 < _bump_height(r, torch.tensor([0, 0, 1.0], dtype=torch.float64)) < 1.05
    neumann = clone_mesh(target, roi, bump_patch(), boundary="neumann")
    assert neumann.info["seam_gap_rel"] > 0.01  # the thesis's no-flux variant opens the seam


def test_clone_bump_onto_sphere_cap(sphere):
    mesh, roi = sphere
    r = clone_mesh(mesh, roi, bump_patch())
    out = r.mesh
    topo = out.topology
    assert r.info["seam_gap_rel"] <= 0.01 and r.info["seam_gap"] == 0.0
    assert len(topo.boundary_loops) == 0 and topo.n_components == 1
    assert out.verts_packed().shape[0] - topo.n_edges + out.faces_packed().shape[0] == 2  # still a sphere
    assert 0.95 < _bump_height(r, torch.tensor([0, 0, 1.0], dtype=torch.float64)) < 1.1
    ext = r.node_ids[r.classes == EXT]
    assert float((out.verts_packed()[ext].norm(dim=1) - 1).abs().max()) < 0.05  # Ext keeps the sphere


# ---- acceptance 3: bad input ------------------------------------------------------------------
def test_bad_input_errors(sphere):
    mesh, roi = sphere
    v, f = grid(20, 20)
    plane = Meshes(v, f)
    r = (v[:, :2] - 0.5).norm(dim=1)
    with pytest.raises(MeshError, match="ROI") as e:
        clone_mesh(plane, (r > 0.15) & (r < 0.4), bump_patch())  # an annulus
    assert e.value.problem == "region_not_disk"
    with pytest.raises(MeshError) as e:
        clone_mesh(plane, v[:, 0] < 0.5, bump_patch())
    assert e.value.problem == "roi_touches_border"
    with pytest.raises(MeshError, match="patch") as e:
        clone_mesh(mesh, roi, mesh)  # a closed patch
    assert e.value.problem == "region_not_disk"
    tri = Meshes(torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, 0.1]], dtype=torch.float64),
                 torch.tensor([[0, 1, 3], [1, 2, 3], [2, 0, 3]]))
    with pytest.raises(MeshError) as e:
        clone_mesh(mesh, roi, tri)
    assert e.value.problem == "too_few_boundary_vertices"
    patch = bump_patch()
    p_loop = patch.topology.boundary_loops[0]
    loop = extract_region(mesh, vertex_mask=roi).loop
    with pytest.raises(MeshError) as e:
        clone_mesh(mesh, roi, patch, roi_pair=[int(loop[0]), int(loop[1])], patch_pair=[int(p_loop[1]), int(p_loop[0])])
    assert e.value.problem == "inconsistent_orientation"
    with pytest.raises(InputError, match="n_tr"):
        clone_mesh(mesh, roi, patch, n_tr=0)
    with pytest.raises(InputError, match="offset='none'"):
        clone_mesh(mesh, roi, patch, offset="none")  # the sphere has negative coordinates


def test_params_yaml_is_the_defaults():
    from pathlib import Path

    assert load_clone_params(Path(__file__).parents[1] / "configs" / "clone.yaml") == CloneParams()
    with pytest.raises(InputError, match="boundary"):
        load_clone_params(None, {"boundary": "robin"})


# ---- CLI ----------------------------------------------------------------------------------------
def test_cli_clone(tmp_path, sphere, capsys):
    mesh, roi = sphere
    mesh.save(tmp_path / "t.obj")
    bump_patch(15).save(tmp_path / "p.obj")
    np.savetxt(tmp_path / "roi.txt", torch.nonzero(roi).reshape(-1).numpy(), fmt="%d")
    args = ["clone", str(tmp_path / "t.obj"), str(tmp_path / "roi.txt"), str(tmp_path / "p.obj"),
            str(tmp_path / "o.obj"), "--report", str(tmp_path / "r.json"), "--set", "n_tr=2", "--quiet"]
    assert main(args) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["seam_gap"] == 0.0 and report["params"]["n_tr"] == 2
    out = Meshes.load(tmp_path / "o.obj", validate=False)
    assert out.verts_packed().shape[0] == report["counts"]["output_vertices"]
    assert main(args) == 2  # never over an existing output without --overwrite
    np.savetxt(tmp_path / "bad.txt", np.arange(20), fmt="%d")
    capsys.readouterr()
    assert main(["clone", str(tmp_path / "t.obj"), str(tmp_path / "bad.txt"), str(tmp_path / "p.obj"),
                 str(tmp_path / "o2.obj"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ROI" in err
