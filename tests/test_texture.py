"""GTT geometry without the decoders: textures, regions, boundary refinement and fan splits,
bijection, disk maps, soft constraints and the assembly of M_T (spec §5, §7)."""

import math

import numpy as np
import pytest
import torch

from torchsurf.errors import InputError, MeshError
from torchsurf.structures import Meshes, grid, icosphere, torus
from torchsurf.texture import (
    TransferParams,
    allocate,
    boundary_offset,
    circle_angles,
    extract_region,
    fan_split,
    height_field_texture,
    load_texture,
    prepare_transfer,
    refine_loop,
    signed_areas,
    texture_from_mesh,
    tutte_disk,
)
from torchsurf.texture.constraints import dedup_pairs, draw_count
from torchsurf.texture.textures import geometry_image_texture


def bump(n: int) -> torch.Tensor:
    """(n, n) heights, zero on the border: sin(pi x) sin(pi y) over the pixel grid."""
    s = torch.sin(torch.arange(n, dtype=torch.float64) * math.pi / (n - 1))
    return s[:, None] * s[None, :]


def plane_case(tex_n: int = 25, base_n: int = 11):
    """A plane [0, 10]^2 (spacing 1), the square P = [2, 8]^2 and a texture whose grid subdivides
    P's by 4: the exact transfer is the scaled texture translated (see test_flat_plane_targets)."""
    v, f = grid(base_n, base_n, size=base_n - 1.0)
    base = Meshes(v, f)
    mask = (v[:, 0] >= 2) & (v[:, 0] <= 8) & (v[:, 1] >= 2) & (v[:, 1] <= 8)
    return base, mask, height_field_texture(bump(tex_n), amplitude=3.0)


def sphere_cap(level: int = 3, height: float = 0.4):
    v, f = icosphere(level)
    base = Meshes(v, f)
    return base, v[:, 2] > height


def euler(m: Meshes) -> int:
    return m.verts_packed().shape[0] - m.topology.n_edges + m.faces_packed().shape[0]


def polygon_area(p: torch.Tensor) -> float:
    return 0.5 * float((p[:, 0] * p[:, 1].roll(-1) - p[:, 0].roll(-1) * p[:, 1]).sum())


# ---- textures -----------------------------------------------------------------------------
def test_height_field_texture_layout():
    tex = height_field_texture(torch.arange(12.0).reshape(3, 4), amplitude=0.5)
    assert tex.rest.shape == (12, 3) and tex.faces.shape == (12, 3) and tex.grid_shape == (3, 4)
    assert torch.equal(tex.rest[5], torch.tensor([1.5, 1.5, 0.0], dtype=torch.float64))  # row 1, col 1
    assert float(tex.verts[7, 2]) == 3.5 and tex.is_height_field
    assert bool((signed_areas(tex.rest[:, :2], tex.faces) > 0).all())  # counter-clockwise from +z
    boundary = torch.zeros(12, dtype=torch.bool)
    boundary[tex.loop] = True
    assert tex.loop.numel() == 2 * 2 + 2 * 3 and polygon_area(tex.rest[tex.loop]) > 0
    assert not bool(boundary[tex.faces].all(1).any())  # no triangle has three boundary corners


def test_image_and_npy_textures(tmp_path):
    from PIL import Image

    img = (np.arange(30).reshape(5, 6) * 8).astype(np.uint8)
    Image.fromarray(img).save(tmp_path / "t.png")
    tex = load_texture(tmp_path / "t.png", amplitude=2.0)
    assert tex.grid_shape == (5, 6)
    assert torch.allclose(tex.verts[:, 2], torch.as_tensor(img.reshape(-1) / 255.0 * 2.0))
    np.save(tmp_path / "g.npy", np.ones((4, 4, 3)))
    geo = load_texture(tmp_path / "g.npy", amplitude=0.5)
    assert not geo.is_height_field and torch.equal(geo.displacement, torch.full((16, 3), 0.5, dtype=torch.float64))
    with pytest.raises(InputError, match="unsupported texture format"):
        (tmp_path / "t.txt").write_text("1")
        load_texture(tmp_path / "t.txt")


def test_height_field_mesh_texture():
    v, f = grid(6, 5, height=lambda x, y: x * y)
    tex = texture_from_mesh(Meshes(v, f))
    assert torch.equal(tex.verts, v) and torch.equal(tex.rest[:, 2], torch.zeros(30, dtype=torch.float64))
    assert tex.is_height_field and tex.loop.numel() == 2 * 5 + 2 * 4 and polygon_area(tex.rest[tex.loop]) > 0


def test_texture_errors():
    v, f = icosphere(1)
    with pytest.raises(MeshError) as e:
        texture_from_mesh(Meshes(v, f))
    assert e.value.problem == "texture_without_boundary"
    v, f = grid(6, 6)
    keep = ~((v[f][:, :, 0] > 0.3) & (v[f][:, :, 0] < 0.7) & (v[f][:, :, 1] > 0.3) & (v[f][:, :, 1] < 0.7)).all(1)
    with pytest.raises(MeshError) as e:  # an annulus
        texture_from_mesh(Meshes(v, f[keep]).drop_unreferenced())
    assert e.value.problem == "texture_not_disk"
    folded = v.clone()
    folded[14, 0] = 2.0  # an interior vertex pulled across its neighbours
    with pytest.raises(MeshError) as e:
        texture_from_mesh(Meshes(folded, f))
    assert e.value.problem == "texture_folded"
    with pytest.raises(InputError, match="at least 2 x 2"):
        height_field_texture(torch.zeros(1, 5))


# ---- region -------------------------------------------------------------------------------
def test_extract_region_orders_boundary_with_region_on_the_left():
    base, mask = sphere_cap()
    reg = extract_region(base, vertex_mask=mask)
    faces = base.faces_packed()
    assert torch.equal(reg.faces, mask[faces].all(1))
    loop = reg.loop.tolist()
    directed = {(a, b) for a, b, c in faces[reg.faces].tolist() for a, b in ((a, b), (b, c), (c, a))}
    assert all((loop[t], loop[(t + 1) % len(loop)]) in directed for t in range(len(loop)))
    assert set(reg.interior.tolist()) | set(loop) == set(reg.vertices.tolist())
    same = extract_region(base, face_mask=reg.faces)
    assert torch.equal(same.loop, reg.loop) and torch.equal(same.interior, reg.interior)


@pytest.mark.parametrize("case", ["two_pieces", "annulus", "pinched", "closed", "empty"])
def test_region_not_disk(case):
    v, f = grid(9, 9, size=8.0)
    x, y = v[:, 0], v[:, 1]
    masks = {
        "two_pieces": ((x <= 2) & (y <= 2)) | ((x >= 5) & (y >= 5)),
        "annulus": (x >= 1) & (x <= 7) & (y >= 1) & (y <= 7) & ~((x == 4) & (y == 4)),
        "pinched": ((x >= 2) & (x <= 4) & (y <= 2)) | ((x <= 2) & (y >= 2) & (y <= 4)),  # touch at (2, 2)
        "empty": (x == 0),
    }
    if case == "closed":
        tv, tf = torus(8, 6)
        base, mask = Meshes(tv, tf), torch.ones(tv.shape[0], dtype=torch.bool)
    else:
        base, mask = Meshes(v, f), masks[case]
    with pytest.raises(MeshError) as e:
        extract_region(base, vertex_mask=mask)
    assert e.value.problem == "region_not_disk"


def test_region_bad_masks():
    base, mask = sphere_cap(2)
    with pytest.raises(InputError, match="exactly one"):
        extract_region(base)
    with pytest.raises(InputError, match="bool mask"):
        extract_region(base, vertex_mask=mask[:-1])


# ---- boundary -----------------------------------------------------------------------------
def test_allocate_rules():
    lengths = torch.tensor([1.0, 2.0, 3.0, 0.5], dtype=torch.float64)
    assert allocate(lengths, 13).tolist() == [2, 4, 6, 1]  # 13 * l / 6.5 exactly
    assert allocate(lengths, 10).tolist() == [2, 3, 4, 1]  # cumulative shares 1.54, 4.62, 9.23, 10 rounded
    assert allocate(lengths, 10, "equal_per_edge").tolist() == [2, 3, 3, 2]
    # nearly equal edges: the cumulative count never strays half a point from proportional
    g = torch.Generator().manual_seed(0)
    lengths = 1 + 1e-4 * torch.rand(64, generator=g, dtype=torch.float64)
    for count in (92, 132, 533):
        c = allocate(lengths, count)
        exact = count * lengths.cumsum(0) / lengths.sum()
        assert int(c.sum()) == count and bool((c >= 0).all())
        assert float((c.cumsum(0) - exact).abs().max()) <= 0.5 + 1e-12
    with pytest.raises(InputError, match="refine rule"):
        allocate(lengths, 3, "nope")


def test_refine_loop_points_lie_on_edges_evenly():
    base, mask = sphere_cap()
    verts = base.verts_packed()
    reg = extract_region(base, vertex_mask=mask)
    n_b = reg.loop.numel()
    ref = refine_loop(verts, reg.loop, 3 * n_b + 5)
    assert ref.positions.shape[0] == 3 * n_b + 5 and int(ref.counts.sum()) == 2 * n_b + 5
    original = ref.source >= 0
    assert torch.equal(ref.source[original], reg.loop)
    assert torch.equal(ref.positions[original], verts[reg.loop])
    starts = torch.nonzero(original).reshape(-1).tolist()
    for t, (s, k) in enumerate(zip(starts, ref.counts.tolist())):
        a, b = verts[reg.loop[t]], verts[reg.loop[(t + 1) % n_b]]
        seg = ref.positions[s:s + k + 2] if t + 1 < n_b else torch.cat([ref.positions[s:], b[None]])
        steps = (seg[1:] - seg[:-1]).norm(dim=1)
        assert torch.allclose(steps, (b - a).norm() / (k + 1) * torch.ones_like(steps), atol=1e-12)
    with pytest.raises(MeshError) as e:
        refine_loop(verts, reg.loop, n_b - 1)
    assert e.value.problem == "boundary_count_mismatch"


def test_fan_split_single_and_double_edges():
    # square (0,1,2,3) cut into (0,1,2) and (0,2,3); "P" is the outside; its loop runs 1 -> 0 -> 3 -> 2 -> 1
    verts = torch.tensor([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0, 0], [0, 0.25, 0], [0, 0.75, 0],
                          [1, 0.5, 0]], dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    loop = torch.tensor([1, 0, 3, 2])
    points = [torch.tensor([4]), torch.tensor([5, 6]), torch.tensor([], dtype=torch.long), torch.tensor([7])]
    out, cen = fan_split(faces, verts, loop, points, 8)
    # face (0,1,2) has edges 0->1 (point 4) and 1->2 (point 7) refined: a centroid fan; (0,2,3) one edge: a fan from 2
    assert cen.shape == (1, 3) and torch.allclose(cen[0], verts[[0, 1, 2]].mean(0))
    allv = torch.cat([verts, cen])
    area = signed_areas(allv[:, :2], out)
    assert bool((area > 0).all()) and math.isclose(float(area.sum()), 1.0)
    assert out.shape[0] == 5 + 3  # 5 around the centroid (polygon 0,4,1,7,2), 3 from vertex 2 (chain 3,6,5,0)
    # no T-junction: every refined point is a corner of the faces along its edge
    assert {4, 5, 6, 7} <= set(out.reshape(-1).tolist())


def test_boundary_offset_modes():
    assert boundary_offset(10, 23) == 3 and boundary_offset(10, -1) == 9
    r = [boundary_offset(50, "random", seed=s) for s in range(8)]
    assert r == [boundary_offset(50, "random", seed=s) for s in range(8)] and len(set(r)) > 1
    assert all(0 <= x < 50 for x in r)
    pos = torch.stack([torch.cos(torch.arange(8.0)), torch.sin(torch.arange(8.0)), torch.zeros(8)], 1).double()
    assert boundary_offset(8, "nearest", positions=pos, start_point=pos[5] * 1.1) == 5
    with pytest.raises(InputError, match="start_point"):
        boundary_offset(8, "nearest", positions=pos)
    with pytest.raises(InputError, match="start_offset"):
        boundary_offset(8, "first")


# ---- disk maps ----------------------------------------------------------------------------
def _check_disk_map(uv, faces, loop, angles):
    area = signed_areas(uv, faces)
    assert bool((area > 0).all()), f"{int((area <= 0).sum())} flipped triangles"
    # all positive and the areas sum to the boundary polygon's: the map covers it once (a bijection)
    assert math.isclose(float(area.sum()), polygon_area(uv[loop]), rel_tol=1e-10)
    assert torch.allclose(uv[loop].norm(dim=1), torch.ones(loop.numel(), dtype=uv.dtype), atol=1e-14)
    assert torch.allclose(torch.atan2(uv[loop, 1], uv[loop, 0]) % (2 * math.pi), angles % (2 * math.pi), atol=1e-12)


def test_tutte_disk_is_bijective_on_texture_and_curved_region():
    tex = height_field_texture(bump(30))
    theta = circle_angles(tex.rest[tex.loop])
    assert torch.allclose(theta.diff(), torch.full((theta.numel() - 1,), 2 * math.pi / theta.numel(),
                                                   dtype=torch.float64))  # uniform on a grid
    _check_disk_map(tutte_disk(tex.rest, tex.faces, tex.loop, theta), tex.faces, tex.loop, theta)
    base, mask = sphere_cap(4, 0.2)
    reg = extract_region(base, vertex_mask=mask)
    local = torch.full((base.verts_packed().shape[0],), -1, dtype=torch.long)
    local[reg.vertices] = torch.arange(reg.vertices.numel())
    angles = circle_angles(base.verts_packed()[reg.loop]) + 0.3
    faces = local[base.faces_packed()[reg.faces]]
    _check_disk_map(tutte_disk(base.verts_packed()[reg.vertices], faces, local[reg.loop], angles), faces,
                    local[reg.loop], angles)


def test_texture_meshes_share_the_validated_topology():
    """A texture's meshes (and its scaled copies') reuse the topology it was validated with; the
    disk map of such a Meshes equals the one from positions and faces."""
    tex = height_field_texture(bump(12))
    scaled = tex.scaled(0.5)
    assert scaled.meshes().topology is tex.mesh.topology is tex.meshes(tex.rest).topology
    assert torch.equal(scaled.meshes().verts_packed(), scaled.verts)
    theta = circle_angles(scaled.rest[scaled.loop])
    from_mesh = tutte_disk(scaled.meshes(scaled.rest), None, scaled.loop, theta)
    assert torch.equal(from_mesh, tutte_disk(scaled.rest, scaled.faces, scaled.loop, theta))
    with pytest.raises(InputError, match="faces=None"):
        tutte_disk(scaled.meshes(scaled.rest), scaled.faces, scaled.loop, theta)


def test_prepare_matches_boundary_angles_and_scale():
    base, mask = sphere_cap(3)
    s = prepare_transfer(base, mask, height_field_texture(bump(20), 2.0), TransferParams(start_offset=7))
    n_b = s.texture.loop.numel()
    assert s.offset == 7 and s.refined.positions.shape[0] == n_b
    verts = base.verts_packed()
    bp = (verts[s.region.loop].roll(-1, 0) - verts[s.region.loop]).norm(dim=1).sum()
    bs = (s.texture.verts[s.texture.loop].roll(-1, 0) - s.texture.verts[s.texture.loop]).norm(dim=1).sum()
    assert math.isclose(float(bs), float(bp), rel_tol=1e-12)  # M_S scaled by |b_P| / |b_S|
    # a b_P vertex and its matched b_S vertex sit at the same point of the circle
    local = {int(v): i for i, v in enumerate(s.region.vertices)}
    k = (torch.nonzero(s.refined.source >= 0).reshape(-1) - s.offset) % n_b
    uv_p = s.uv_region[[local[int(v)] for v in s.refined.source[s.refined.source >= 0]]]
    assert torch.allclose(uv_p, s.uv_texture[s.texture.loop[k]], atol=1e-14)
    assert torch.equal(s.fixed_positions[s.texture.loop], s.refined.positions[(torch.arange(n_b) + 7) % n_b])


# ---- soft constraints ---------------------------------------------------------------------
def test_dedup_keeps_the_nearest_pair_per_texture_vertex():
    k = torch.tensor([10, 11, 12, 13, 14])
    j = torch.tensor([5, 3, 5, 3, 8])
    d = torch.tensor([0.3, 0.2, 0.1, 0.2, 0.5], dtype=torch.float64)
    keep = dedup_pairs(k, j, d)
    assert k[keep].tolist() == [11, 12, 14] and j[keep].tolist() == [3, 5, 8]  # tie 0.2: the earlier pair
    assert draw_count(99, 20) == 19 and draw_count(100, 0) == 0
    with pytest.raises(InputError, match="rate"):
        draw_count(10, 120)


def test_constraints_selection_and_height_field_targets():
    base, mask = sphere_cap(4)
    tex = height_field_texture(bump(40) + 0.25, 1.5)  # boundary level 0.25 * 1.5, removed from the heights
    s = prepare_transfer(base, mask, tex, TransferParams(rate=30, seed=3))
    c = s.constraints
    n_i = s.region.interior.numel()
    assert c.drawn == n_i * 30 // 100 and 0 < c.texture_vertex.numel() <= c.drawn
    assert set(c.patch_vertex.tolist()) <= set(s.region.interior.tolist())
    assert c.texture_vertex.unique().numel() == c.texture_vertex.numel()
    assert not bool(s.fixed[c.texture_vertex].any())  # never a Dirichlet vertex
    # nearest in Omega among the interior texture vertices
    free = torch.nonzero(~s.fixed).reshape(-1)
    local = torch.full((base.verts_packed().shape[0],), -1, dtype=torch.long)
    local[s.region.vertices] = torch.arange(s.region.vertices.numel())
    uv_k = s.uv_region[local[c.patch_vertex]]
    brute = torch.cdist(uv_k, s.uv_texture[free]).argmin(1)
    assert torch.equal(free[brute], c.texture_vertex)
    # (3.12): p_k + (h_j - boundary level) n_k, heights scaled with the texture
    from torchsurf.ops import vertex_normals

    n = vertex_normals(base.verts_packed(), base.faces_packed())[c.patch_vertex]
    h = s.texture.verts[c.texture_vertex, 2] - s.texture.verts[s.texture.loop, 2].mean()
    assert torch.allclose(c.targets, base.verts_packed()[c.patch_vertex] + h[:, None] * n, atol=1e-13)
    again = prepare_transfer(base, mask, tex, TransferParams(rate=30, seed=3)).constraints
    assert torch.equal(again.texture_vertex, c.texture_vertex) and torch.equal(again.targets, c.targets)
    other = prepare_transfer(base, mask, tex, TransferParams(rate=30, seed=4)).constraints
    assert not torch.equal(other.patch_vertex.sort().values, c.patch_vertex.sort().values)


def test_flat_plane_targets_are_the_translated_texture():
    """On a plane with P's grid a subgrid of the texture's, the aligned bijection and the
    constraints all agree with one rigid placement of the texture: V = V_S + t."""
    base, mask, tex = plane_case()
    s = prepare_transfer(base, mask, tex, TransferParams(rate=100, start_offset=0))
    assert s.scale == 0.25 and s.refined.counts.tolist() == [3] * 24
    t = s.fixed_positions[s.texture.loop[0]] - s.texture.verts[s.texture.loop[0]]
    exact = s.texture.verts + t
    assert torch.allclose(s.fixed_positions[s.fixed], exact[s.fixed], atol=1e-13)
    c = s.constraints
    assert c.texture_vertex.numel() == s.region.interior.numel() == 25
    assert torch.allclose(c.targets, exact[c.texture_vertex], atol=1e-13)


def test_vector_displacement_frames_agree():
    """(3.15): the patch frame at k and the texture frame at its partner j are the same
    directions on a plane, so tangential displacements land where the texture has them."""
    base, mask, _ = plane_case()
    d = torch.zeros(25, 25, 3, dtype=torch.float64)
    d[..., 0] = 0.3 * bump(25)
    s = prepare_transfer(base, mask, geometry_image_texture(d), TransferParams(rate=100, start_offset=0))
    c = s.constraints
    shift = c.targets - base.verts_packed()[c.patch_vertex]
    assert shift[:, 2].abs().max() < 1e-12
    expected = s.texture.displacement[c.texture_vertex]
    assert torch.allclose(shift, expected, atol=0.02 * float(expected.norm(dim=1).max()))


# ---- assembly -----------------------------------------------------------------------------
def _output(s):
    v = torch.where(s.fixed[:, None], s.fixed_positions, s.texture.verts)
    return Meshes(s.assembly.verts(v), s.assembly.faces)  # validated: manifold, oriented, no zero-area face


@pytest.mark.parametrize("case", ["cap", "notched", "torus"])
def test_assembly_is_a_valid_manifold_with_the_base_topology(case):
    if case == "torus":
        v, f = torus(24, 12)
        base = Meshes(v, f)
        mask = (v[:, 0] > 0.6) & (v[:, 1].abs() < 0.5) & (v[:, 2] > 0.05)
    else:
        base, mask = sphere_cap(3, 0.3)
        if case == "notched":  # remove a rim face of P: outside, it has two refined edges (a centroid fan)
            reg = extract_region(base, vertex_mask=mask)
            faces = base.faces_packed()
            on_rim = torch.zeros(base.verts_packed().shape[0], dtype=torch.bool)
            on_rim[reg.loop] = True
            notch = torch.nonzero(reg.faces & (on_rim[faces].sum(1) == 2)).reshape(-1)[0]
            mask = reg.faces.clone()
            mask[notch] = False
            mask = extract_region(base, face_mask=mask)
    s = prepare_transfer(base, mask, height_field_texture(bump(31), 2.0), TransferParams(start_offset=5))
    out = _output(s)
    a = s.assembly
    assert euler(out) == euler(base) and out.topology.n_components == 1
    assert len(out.topology.boundary_loops) == len(base.topology.boundary_loops)
    n_int = s.texture.n_verts - s.texture.loop.numel()
    n_cen = a.static_verts.shape[0] - (base.verts_packed().shape[0] - s.region.interior.numel()) \
        - s.refined.inserted.numel()
    assert out.verts_packed().shape[0] == base.verts_packed().shape[0] - s.region.interior.numel() \
        + s.refined.inserted.numel() + n_cen + n_int
    if case == "notched":
        assert n_cen > 0
    # index maps: kept base vertices keep their positions; b_S[k] sits on refined b_P[(k + offset) % n]
    kept = a.base_vertex >= 0
    assert torch.equal(out.verts_packed()[kept], base.verts_packed()[a.base_vertex[kept]])
    n_b = s.texture.loop.numel()
    assert torch.equal(a.texture_vertex[a.seam[(torch.arange(n_b) + s.offset) % n_b]], s.texture.loop)
    assert int(a.texture_faces.sum()) == s.texture.faces.shape[0]


def test_parametric_examples_are_outward_and_dm_of_flat_texture_lies_on_the_surface():
    from torchsurf.ops import vertex_normals
    from torchsurf.texture.examples import parametric_surface

    for kind in ("cylinder", "sphere", "torus"):
        s = parametric_surface(kind, 32, 16)
        tt, ss = torch.meshgrid(s.t, s.s, indexing="ij")
        exact = s.normal(tt.reshape(-1), ss.reshape(-1))
        n = vertex_normals(s.mesh.verts_packed(), s.mesh.faces_packed())[:exact.shape[0]]
        assert float((n * exact).sum(1).min()) > 0.99, kind
        dm = s.displacement_mapping(height_field_texture(torch.zeros(5, 7)), (-0.3, 0.3), (-0.2, 0.4))
        assert torch.allclose(dm[0], s.point(torch.tensor(-0.3).double(), torch.tensor(-0.2).double()))
        assert torch.allclose(dm[-1], s.point(torch.tensor(0.3).double(), torch.tensor(0.4).double()))


def test_selected_vertices_from_mask_or_ids():
    from torchsurf.texture.region import selected_vertices

    mask = torch.tensor([True, False, False, True])
    assert selected_vertices(mask, 4, "sel") is mask
    assert torch.equal(selected_vertices(torch.tensor([3, 0, 3]), 4, "sel"), mask)
    assert not selected_vertices(torch.tensor([], dtype=torch.long), 4, "sel").any()
    with pytest.raises(InputError, match="one entry per vertex"):
        selected_vertices(mask[:3], 4, "sel")
    with pytest.raises(InputError, match=r"sel: vertex ids must lie in \[0, 4\), got \[0, 4\]"):
        selected_vertices(torch.tensor([0, 4]), 4, "sel")
    with pytest.raises(InputError, match="1-D integer vertex ids"):
        selected_vertices(torch.tensor([0.0, 1.0]), 4, "sel")
