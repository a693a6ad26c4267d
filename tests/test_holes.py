"""Hole filling pre-processing (torchsurf.restoration.holes): cut, close, measure."""

import math

import pytest
import torch
from conftest import MESH_DIR

from torchsurf import Meshes, grid, icosphere
from torchsurf.errors import InputError, MeshError
from torchsurf.ops import corner_angles, dihedral_angles, edge_lengths, face_normals
from torchsurf.restoration import holes
from torchsurf.restoration.holes import close_holes, cut_hole, damaged_edges
from torchsurf.restoration.metrics import point_surface_distance
from torchsurf.structures.summary import mesh_summary


def _euler(mesh: Meshes) -> int:
    return mesh_summary(mesh)["euler_characteristic"]


def _fill_quality(cut, result) -> dict:
    """Measured facts of a fill of ``cut``: distance of the patch vertices to the removed
    surface over its bounding-box diagonal, smallest patch angle (degrees), smallest normal dot
    product across the edges of patch faces, mean patch edge over mean rim edge."""
    m = result.meshes
    v, f = m.verts_packed(), m.faces_packed()
    removed = cut.removed_verts
    diag = (removed.max(0).values - removed.min(0).values).norm()
    dist = point_surface_distance(v[result.patch_vertices], removed, cut.removed_faces)
    n = face_normals(v, f)
    pf = result.patch_faces
    dots = (n[pf][:, None, :] * n[m.topology.face_adjacency[pf]]).sum(-1)
    e = m.topology.edges
    patch_edges = edge_lengths(v, e[result.patch_vertices[e].any(1)])
    rim_edges = torch.cat([(v[lp.roll(-1)] - v[lp]).norm(dim=1) for lp in result.loops])
    return {"dist": float(dist.max() / diag),
            "min_angle": math.degrees(float(corner_angles(v, f)[pf].min())),
            "min_dot": float(dots.min()),
            "edge_ratio": float(patch_edges.mean() / rim_edges.mean())}


def _assert_extends_input(cut, result):
    """Original vertices and faces keep their indices; the new ones are appended."""
    v0, f0 = cut.meshes.verts_packed(), cut.meshes.faces_packed()
    v, f = result.meshes.verts_packed(), result.meshes.faces_packed()
    assert torch.equal(v[: len(v0)], v0) and torch.equal(f[: len(f0)], f0)
    assert not result.patch_vertices[: len(v0)].any() and result.patch_vertices[len(v0):].all()
    assert not result.patch_faces[: len(f0)].any() and result.patch_faces[len(f0):].all()
    rim = torch.zeros_like(result.patch_vertices)
    rim[torch.cat(result.loops)] = True
    assert torch.equal(result.damaged_vertices, result.patch_vertices | rim)
    assert result.meshes.reports[0].ok  # validated: manifold, oriented, no zero-area face


@pytest.fixture(scope="module")
def sphere():
    return Meshes(*icosphere(4))


def test_sphere_hole_closed_smoothly(sphere):
    cut = cut_hole(sphere, 0, 0.45)
    assert cut.loops == [0] and _euler(cut.meshes) == 1
    result = close_holes(cut.meshes)
    _assert_extends_input(cut, result)
    assert len(result.meshes.topology.boundary_loops) == 0 and _euler(result.meshes) == 2
    assert int(result.patch_vertices.sum()) > 50
    q = _fill_quality(cut, result)
    radius = result.meshes.verts_packed()[result.patch_vertices].norm(dim=1)
    assert float((radius - 1).abs().max()) < 0.01  # measured 0.0056 (cotan bi-Laplacian)
    assert q["dist"] < 0.01  # measured 0.0037 of the removed surface's diagonal
    assert q["min_angle"] > 20 and q["min_dot"] > 0.98  # measured 28 deg, 0.995
    assert 0.7 < q["edge_ratio"] < 1.5


def test_bilaplacian_beats_harmonic_on_the_sphere(sphere):
    cut = cut_hole(sphere, 7, 0.45)
    err = {}
    for fairing in ("harmonic", "bilaplacian"):
        v = close_holes(cut.meshes, fairing=fairing).meshes.verts_packed()[len(cut.meshes.verts_packed()):]
        err[fairing] = float((v.norm(dim=1) - 1).abs().max())
    # the membrane sags towards the flat fill (~0.11); the thin plate follows the sphere
    assert err["bilaplacian"] < 0.01 and err["harmonic"] > 0.05


def test_ear_clipping_fallback_and_two_holes(sphere):
    first = cut_hole(sphere, 0, 0.4)
    far = int((sphere.verts_packed() - sphere.verts_packed()[0]).norm(dim=1).argmax())
    cut = cut_hole(first.meshes, int(torch.nonzero(first.vertex_index == far)[0]), 0.4)
    assert len(cut.meshes.topology.boundary_loops) == 2 and _euler(cut.meshes) == 0
    result = close_holes(cut.meshes, dp_max_loop=0)  # every loop by ear clipping
    assert len(result.meshes.topology.boundary_loops) == 0 and _euler(result.meshes) == 2
    assert len(result.loops) == 2
    radius = result.meshes.verts_packed()[result.patch_vertices].norm(dim=1)
    assert float((radius - 1).abs().max()) < 0.01
    v, f = result.meshes.verts_packed(), result.meshes.faces_packed()
    assert math.degrees(float(corner_angles(v, f)[result.patch_faces].min())) > 10  # measured 14


def test_planar_hole_stays_planar_and_outer_border_kept():
    v, f = grid(15, 15, jitter=0.3)
    sheet = Meshes(v, f)
    cut = cut_hole(sheet, 7 * 15 + 7, 0.25)
    assert len(cut.meshes.topology.boundary_loops) == 2
    result = close_holes(cut.meshes, keep_longest_open=True)
    loops = result.meshes.topology.boundary_loops
    assert len(loops) == 1 and loops[0].numel() == 4 * 14  # only the sheet's border is left
    patch = result.meshes.verts_packed()[result.patch_vertices]
    assert float(patch[:, 2].abs().max()) < 1e-12  # planar data: the fill is exactly planar
    inside = point_surface_distance(patch, cut.removed_verts, cut.removed_faces)
    assert float(inside.max()) < 1e-12  # and inside the hole
    n = face_normals(result.meshes.verts_packed(), result.meshes.faces_packed())[result.patch_faces]
    assert float(n[:, 2].min()) > 0.999  # same side as the sheet: none flipped


def test_closing_a_flat_sheet_border_does_not_fold():
    # the lid meets the sheet at 180 degrees; the bi-Laplacian fill would overshoot and fold,
    # so that loop is re-faired harmonically
    sheet = Meshes(*grid(12, 12))
    result = close_holes(sheet)
    assert len(result.meshes.topology.boundary_loops) == 0 and _euler(result.meshes) == 2
    v, f = result.meshes.verts_packed(), result.meshes.faces_packed()
    n = face_normals(v, f)[result.patch_faces]
    assert float(n[:, 2].max()) < -0.999  # the lid faces down, every face
    assert math.degrees(float(corner_angles(v, f)[result.patch_faces].min())) > 10


def _triangulations(i: int, k: int):
    """Every triangulation of the polygon i..k as a list of faces (i, k, m)."""
    if k - i < 2:
        yield []
        return
    for m in range(i + 1, k):
        for left in _triangulations(i, m):
            for right in _triangulations(m, k):
                yield [(i, k, m)] + left + right


def _liepa_weight(pos, rim, faces):
    """(largest dihedral angle between adjacent faces and against the rim, total area)."""
    n = len(pos)
    cross = torch.stack([torch.linalg.cross(pos[k] - pos[i], pos[m] - pos[i]) for i, k, m in faces])
    unit = cross / cross.norm(dim=1, keepdim=True)
    owner = {}
    for f, (i, k, m) in enumerate(faces):
        for a, b in ((i, k), (k, m), (m, i)):
            owner.setdefault((min(a, b), max(a, b)), []).append(f)
    worst = 0.0
    for (a, b), fs in owner.items():
        if len(fs) == 2:
            other = unit[fs[1]]
        else:  # a loop edge: the rim face across it (edge t -> t+1, or n-1 -> 0)
            other = rim[n - 1] if (a, b) == (0, n - 1) else rim[a]
        worst = max(worst, float(torch.arccos((unit[fs[0]] @ other).clamp(-1, 1))))
    return worst, float(cross.norm(dim=1).sum() / 2)


def test_dynamic_programme_is_the_minimum_weight_triangulation():
    g = torch.Generator().manual_seed(4)
    for n in (5, 6, 7, 8, 7, 8):
        t = torch.linspace(0, 2 * math.pi, n + 1, dtype=torch.float64)[:-1]
        pos = torch.stack([torch.cos(t), torch.sin(t), 0.4 * torch.rand(n, generator=g, dtype=torch.float64)], 1)
        rim = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64)
                                            + torch.tensor([0, 0, 2.0], dtype=torch.float64), dim=1)
        got = holes._triangulate_dp(pos.numpy(), rim.numpy(), set())
        got_w = _liepa_weight(pos, rim, [tuple(f) for f in got.tolist()])
        weights = [_liepa_weight(pos, rim, tri) for tri in _triangulations(0, n - 1)]
        best = min(weights)
        # the largest dihedral angle is the brute-force minimum; the area breaks ties per
        # sub-polygon (Liepa's recursion), so it is near, not always at, the global minimum
        assert got_w[0] == pytest.approx(best[0], abs=1e-12)
        assert got_w[1] <= 1.01 * min(w[1] for w in weights if w[0] <= best[0] + 1e-12)


def test_patch_avoids_chords_that_are_mesh_edges():
    # two faces of a tetrahedron: their shared edge joins two non-adjacent loop vertices, so
    # the only valid closing chord is the other diagonal
    v = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=torch.float64)
    two = Meshes(v, torch.tensor([[0, 2, 1], [0, 3, 2]]))
    result = close_holes(two)
    assert len(result.meshes.topology.boundary_loops) == 0 and _euler(result.meshes) == 2
    Meshes(result.meshes.verts_packed(), result.meshes.faces_packed(), validate=True)


def test_cut_hole_removes_non_manifold_pinch():
    # a stretched grid with a spike at the vertex between two removed vertices: the naive cut
    # leaves that vertex with two separate fans
    v, f = grid(11, 7)
    v = v * torch.tensor([10.0, 18.0, 1.0], dtype=torch.float64)
    spike, center = 5 * 7 + 3, 6 * 7 + 3
    v[spike, 2] = 5.0
    naive = (v - v[center]).norm(dim=1) < 2.05
    kept = f[~naive[f].any(1)]
    assert "non_manifold_vertices" in {p.name for p in Meshes(v, kept, validate=False).reports[0].errors}
    cut = cut_hole(Meshes(v, f), center, 2.05)
    assert not (cut.vertex_index == spike).any()
    assert int(cut.removed_face_mask.sum()) == int(naive[f].any(1).sum()) + 2
    assert len(cut.loops) == 1
    assert len(close_holes(cut.meshes, loops=cut.loops).meshes.topology.boundary_loops) == 1


def test_cut_hole_keeps_the_largest_piece():
    v, f = icosphere(3)
    v = v * torch.tensor([1.0, 1.0, 5.0], dtype=torch.float64)  # a long ellipsoid
    mesh = Meshes(v, f)
    center = int(((v[:, 2] - 1.0).abs() + (v[:, 0] - 1).abs()).argmin())  # on the side, above the middle
    cut = cut_hole(mesh, center, 2.5)  # the ball cuts the whole cross-section
    assert cut.meshes.topology.n_components == 1 and len(cut.loops) == 1
    kept_z = cut.meshes.verts_packed()[:, 2]
    assert float(kept_z.max()) < 0 < float(cut.removed_verts[:, 2].max())  # the smaller upper cap went
    # the removed sub-surface plus the kept faces are the input, positions unchanged
    assert int(cut.removed_face_mask.sum()) + cut.meshes.faces_packed().shape[0] == f.shape[0]
    assert torch.equal(cut.removed_verts, v[cut.removed_vertex_index])
    assert torch.equal(cut.meshes.verts_packed(), v[cut.vertex_index])


def test_geodesic_cut_is_one_disk(sphere):
    cut = cut_hole(sphere, 3, 0.5, geodesic=True)
    assert len(cut.loops) == 1 and _euler(cut.meshes) == 1
    euclid = cut_hole(sphere, 3, 0.5)
    assert int(cut.removed_face_mask.sum()) < int(euclid.removed_face_mask.sum())  # geodesic ball is smaller


def test_damaged_edges(sphere):
    cut = cut_hole(sphere, 0, 0.3)
    result = close_holes(cut.meshes)
    e = result.meshes.topology.edges
    de = damaged_edges(result.meshes, result.damaged_vertices)
    brute = torch.tensor([bool(result.damaged_vertices[i]) or bool(result.damaged_vertices[j]) for i, j in e.tolist()])
    assert torch.equal(de, brute) and 0 < int(de.sum()) < e.shape[0]
    with pytest.raises(InputError, match="bool"):
        damaged_edges(result.meshes, result.damaged_vertices.long())


def test_bad_inputs(sphere):
    v, f = icosphere(1)
    batch = Meshes([v, v], [f, f])
    with pytest.raises(InputError, match="batch of 2"):
        close_holes(batch)
    with pytest.raises(InputError, match="do not exist"):
        close_holes(sphere, loops=[0])
    closed = close_holes(sphere)  # nothing to fill
    assert closed.meshes.faces_packed().shape[0] == 5120 and not closed.patch_vertices.any()
    cut = cut_hole(sphere, 0, 0.3)
    with pytest.raises(InputError, match="either loops or keep_longest_open"):
        close_holes(cut.meshes, loops=[0], keep_longest_open=True)
    with pytest.raises(InputError, match="repeat"):
        close_holes(cut.meshes, loops=[0, 0])
    with pytest.raises(InputError, match="fairing"):
        close_holes(cut.meshes, fairing="membrane")
    from conftest import two_tetrahedra_sharing_vertex

    bowtie = Meshes(*two_tetrahedra_sharing_vertex(), validate=False)
    with pytest.raises(MeshError, match="non-manifold") as info:
        close_holes(bowtie)
    assert info.value.problem == "non_manifold_vertices"
    with pytest.raises(MeshError):
        cut_hole(bowtie, 1, 0.5)
    with pytest.raises(InputError, match="radius"):
        cut_hole(sphere, 0, 0.0)
    with pytest.raises(InputError, match="whole mesh"):
        cut_hole(sphere, 0, 3.0)


# ---- shared data ------------------------------------------------------------------------
def _load(name: str) -> Meshes:
    path = MESH_DIR / name
    if not path.is_file():
        pytest.skip(f"shared mesh {path} absent")
    return Meshes.load(path)


def _distance_to_edges_sharper_than(mesh: Meshes, degrees: float, border: bool = True) -> torch.Tensor:
    """(V,) distance of every vertex to the nearest vertex of an edge sharper than ``degrees``
    (and of the border)."""
    from scipy.spatial import cKDTree

    v, topo = mesh.verts_packed(), mesh.topology
    marked = torch.zeros(v.shape[0], dtype=torch.bool)
    marked[topo.edges[dihedral_angles(v, topo) > math.radians(degrees)].reshape(-1)] = True
    if border:
        marked |= topo.is_boundary_vertex
    return torch.as_tensor(cKDTree(v[marked].numpy()).query(v.numpy())[0])


@pytest.mark.data
def test_fandisk_curved_hole():
    mesh = _load("fandisk.obj")
    ebar = float(edge_lengths(mesh.verts_packed(), mesh.topology.edges).mean())
    # a smooth but curved spot: far from the creases, on a bent (> 4 deg) edge
    clear = _distance_to_edges_sharper_than(mesh, 30) > 7 * ebar
    bent = _distance_to_edges_sharper_than(mesh, 4, border=False) == 0
    center = int(torch.nonzero(clear & bent & mesh.topology.is_referenced)[0])
    cut = cut_hole(mesh, center, 5 * ebar)
    assert len(cut.loops) == 1
    result = close_holes(cut.meshes, loops=cut.loops)
    _assert_extends_input(cut, result)
    assert len(result.meshes.topology.boundary_loops) == 0 and _euler(result.meshes) == 2
    q = _fill_quality(cut, result)
    assert q["dist"] < 0.02 and q["min_angle"] > 10 and q["min_dot"] > 0.9
    assert 0.7 < q["edge_ratio"] < 1.5


@pytest.mark.data
def test_bunny_hole_keeps_the_scan_borders():
    mesh = _load("stanford-bunny.obj")
    n_loops = len(mesh.topology.boundary_loops)
    ebar = float(edge_lengths(mesh.verts_packed(), mesh.topology.edges).mean())
    center = int(torch.where(mesh.topology.is_referenced, _distance_to_edges_sharper_than(mesh, 30), 0).argmax())
    cut = cut_hole(mesh, center, 8 * ebar)
    assert len(cut.loops) == 1 and len(cut.meshes.topology.boundary_loops) == n_loops + 1
    result = close_holes(cut.meshes, loops=cut.loops)
    _assert_extends_input(cut, result)
    assert len(result.meshes.topology.boundary_loops) == n_loops
    assert _euler(result.meshes) == _euler(cut.meshes) + 1
    q = _fill_quality(cut, result)
    assert q["dist"] < 0.02 and q["min_angle"] > 10 and q["min_dot"] > 0.9
    assert 0.7 < q["edge_ratio"] < 1.5
