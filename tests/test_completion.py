"""Context-aware completion pre-processing (torchsurf.restoration.completion)."""

import math

import numpy as np
import pytest
import torch
from conftest import MESH_DIR
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from torchsurf import Meshes, icosphere
from torchsurf.errors import InputError
from torchsurf.ops import angle_defect, dihedral_angles, edge_lengths
from torchsurf.restoration.completion import (
    best_correspondence,
    fandisk_corner_example,
    find_corner,
    merge_patch,
    split_boundary_edges,
)
from torchsurf.restoration.holes import cut_hole
from torchsurf.structures.summary import mesh_summary


@pytest.fixture(scope="module")
def sphere():
    return Meshes(*icosphere(4))


@pytest.fixture(scope="module")
def hole(sphere):
    return cut_hole(sphere, 0, 0.45)


def _shuffled_patch(cut, seed=0, flip=False, offset=0.0):
    """The removed sub-surface with its vertices permuted (so its loop starts elsewhere);
    returns the patch and, per patch vertex, its index in the uncut mesh."""
    g = torch.Generator().manual_seed(seed)
    perm = torch.randperm(cut.removed_verts.shape[0], generator=g)
    faces = torch.argsort(perm)[cut.removed_faces]
    if flip:
        faces = faces[:, [0, 2, 1]]
    return Meshes(cut.removed_verts[perm] + offset, faces), cut.removed_vertex_index[perm]


def _closed_sphere(mesh):
    s = mesh_summary(mesh)
    return s["closed"] and s["euler_characteristic"] == 2 and s["valid"]


def _hops_from(mesh, seed):
    e = mesh.topology.edges.numpy()
    n = mesh.verts_packed().shape[0]
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return torch.as_tensor(shortest_path(g, directed=False, unweighted=True, indices=seed.numpy()).min(0))


def test_best_correspondence_finds_shift_and_direction():
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    hole = np.stack([np.cos(t), np.sin(t), 0.1 * np.cos(3 * t)], 1)
    for r in (-1, 1):
        for s in (0, 5, 11):
            j = np.arange(12)
            patch = hole[(s + r * j) % 12] + 0.05
            assert best_correspondence(patch, hole) == (s, r)


def test_merge_identity_patch_restores_the_sphere(hole):
    patch, origin = _shuffled_patch(hole, offset=0.01)
    c = merge_patch(hole.meshes, None, patch)
    assert _closed_sphere(c.meshes) and not c.patch_reversed
    assert c.meshes.verts_packed().shape[0] == 2562
    # every seam vertex is identified with the patch vertex that was the same sphere vertex
    seam_origin = hole.vertex_index[c.mesh_vertex_index[c.seam]]
    assert torch.equal(seam_origin, origin[c.seam_patch_vertices])
    v = c.meshes.verts_packed()
    # template positions preserved away from the seam; seam vertices sit on b_0
    t = c.template_vertices
    assert torch.equal(v[t], patch.verts_packed()[c.patch_vertex_index[t]])
    assert torch.equal(v[c.seam], hole.meshes.verts_packed()[c.mesh_vertex_index[c.seam]])
    assert torch.equal(c.fidelity_target, v)
    assert int(t.sum()) == patch.verts_packed().shape[0] - c.seam.numel()
    assert int(c.template_faces.sum()) == patch.faces_packed().shape[0]


def test_reversed_template_is_flipped(hole):
    patch, origin = _shuffled_patch(hole, seed=3, flip=True)
    c = merge_patch(hole.meshes, None, patch)
    assert c.patch_reversed and _closed_sphere(c.meshes)
    assert torch.equal(hole.vertex_index[c.mesh_vertex_index[c.seam]], origin[c.seam_patch_vertices])


def test_region_replacement(sphere, hole):
    patch, origin = _shuffled_patch(hole, seed=1)
    c = merge_patch(sphere, hole.removed_face_mask, patch)
    assert _closed_sphere(c.meshes)
    assert torch.equal(c.mesh_vertex_index[c.seam], origin[c.seam_patch_vertices])
    kept = c.mesh_vertex_index >= 0
    assert torch.equal(c.meshes.verts_packed()[kept], sphere.verts_packed()[c.mesh_vertex_index[kept]])


def test_counts_equalised_on_the_shorter_loop(sphere, hole):
    # a template one face ring larger than the hole: the hole's edges are split
    faces = sphere.faces_packed()
    near = torch.zeros(sphere.verts_packed().shape[0], dtype=torch.bool)
    near[faces[hole.removed_face_mask].reshape(-1)] = True
    grown = faces[near[faces].any(1)]
    used = torch.zeros_like(near)
    used[grown.reshape(-1)] = True
    # scaled and shifted like Fig. 2.11: unmoved, its second ring would coincide with b_0
    big = Meshes(1.03 * sphere.verts_packed()[used] + 0.02, (torch.cumsum(used.long(), 0) - 1)[grown])
    n_hole, n_big = hole.meshes.topology.boundary_loops[0].numel(), big.topology.boundary_loops[0].numel()
    assert n_big > n_hole
    c = merge_patch(hole.meshes, None, big)
    assert c.seam.numel() == n_big and _closed_sphere(c.meshes)
    midpoints = (c.mesh_vertex_index < 0) & ~c.template_vertices
    assert int(midpoints.sum()) == n_big - n_hole
    # each midpoint sits halfway between its seam neighbours (they were one hole edge)
    v = c.meshes.verts_packed()
    at = torch.nonzero(midpoints[c.seam]).reshape(-1)
    halfway = 0.5 * (v[c.seam[(at - 1) % c.seam.numel()]] + v[c.seam[(at + 1) % c.seam.numel()]])
    assert torch.allclose(v[c.seam[at]], halfway, atol=1e-12)
    # the other way round: a template smaller than the hole gets its edges split
    small = cut_hole(sphere, 0, 0.3)
    patch = Meshes(small.removed_verts, small.removed_faces)
    c2 = merge_patch(hole.meshes, None, patch)
    assert c2.seam.numel() == n_hole and _closed_sphere(c2.meshes)
    assert int((c2.patch_vertex_index >= patch.verts_packed().shape[0]).sum()) == 0  # split b_P vertices are seam
    assert int(c2.seam_patch_vertices.max()) >= patch.verts_packed().shape[0]


def test_strip_covers_two_rings_on_both_sides(hole):
    patch, _ = _shuffled_patch(hole)
    for rings in (2, 3):
        c = merge_patch(hole.meshes, None, patch, strip_rings=rings)
        hops = _hops_from(c.meshes, c.seam)
        assert torch.equal(c.strip_vertices, hops <= rings)
        assert bool((c.strip_vertices & c.template_vertices).any())
        assert bool((c.strip_vertices & ~c.template_vertices & (hops > 0)).any())
        faces = c.meshes.faces_packed()
        assert torch.equal(c.strip_faces, (hops <= rings - 1)[faces].any(1))
        e = c.meshes.topology.edges
        assert torch.equal(c.strip_edges, c.strip_vertices[e].any(1))
        assert bool((~c.strip_vertices & c.template_vertices).any())  # the template keeps fidelity inside


def test_bad_inputs(sphere, hole):
    patch, _ = _shuffled_patch(hole)
    v, f = icosphere(1)
    with pytest.raises(InputError, match="batch of 2"):
        merge_patch(Meshes([v, v], [f, f]), None, patch)
    with pytest.raises(InputError, match="one boundary loop"):
        merge_patch(hole.meshes, None, sphere)
    with pytest.raises(InputError, match="0 boundary loops"):
        merge_patch(sphere, None, patch)
    with pytest.raises(InputError, match="bool mask"):
        merge_patch(sphere, hole.removed_face_mask.long(), patch)
    two = cut_hole(sphere, 0, 0.3).removed_face_mask
    far = int((sphere.verts_packed() - sphere.verts_packed()[0]).norm(dim=1).argmax())
    two = two | cut_hole(sphere, far, 0.3).removed_face_mask
    with pytest.raises(InputError, match="disk"):
        merge_patch(sphere, two, patch)
    with pytest.raises(InputError, match="strip_rings"):
        merge_patch(hole.meshes, None, patch, strip_rings=0)
    with pytest.raises(InputError, match="three edges"):
        find_corner(sphere)


def test_split_boundary_edges_keeps_a_valid_mesh(hole):
    v, f = hole.meshes.verts_packed().numpy(), hole.meshes.faces_packed().numpy()
    loop = hole.meshes.topology.boundary_loops[0].numpy()
    v2, f2, loop2 = split_boundary_edges(v, f, loop, 7)
    m = Meshes(v2, f2)  # validates: manifold, oriented
    assert len(loop2) == len(loop) + 7 and torch.equal(m.topology.boundary_loops[0].sort().values,
                                                       torch.as_tensor(loop2).sort().values)
    assert np.array_equal(v2[: len(v)], v) and len(f2) == len(f) + 7


@pytest.mark.data
def test_fandisk_corner_example():
    path = MESH_DIR / "fandisk.obj"
    if not path.is_file():
        pytest.skip(f"shared mesh {path} absent")
    mesh = Meshes.load(path)
    ex = fandisk_corner_example(mesh)
    v, topo = mesh.verts_packed(), mesh.topology
    sharp = dihedral_angles(v, topo) > math.radians(30)
    assert int(sharp[(topo.edges == ex.corner).any(1)].sum()) >= 3
    assert abs(float(angle_defect(mesh)[ex.corner]) - math.pi / 2) < 0.1  # a box corner
    c = ex.completion
    n_hole = ex.cut.meshes.topology.boundary_loops[ex.cut.loops[0]].numel()
    n_patch = ex.patch.topology.boundary_loops[0].numel()
    assert n_patch > n_hole and c.seam.numel() == n_patch  # b_P larger; b_0 split to match
    assert _closed_sphere(c.meshes) and not c.patch_reversed
    # the template: the grown removed surface scaled by 1.03 about the corner and shifted 0.3 ebar
    ebar = float(edge_lengths(v, topo.edges).mean())
    pv = c.meshes.verts_packed()[c.template_vertices]
    source = ex.patch.verts_packed()[c.patch_vertex_index[c.template_vertices]]
    assert torch.equal(pv, source)
    d = torch.ones(3, dtype=torch.float64) / math.sqrt(3)
    back = v[ex.corner] + (ex.patch.verts_packed() - v[ex.corner] - 0.3 * ebar * d) / 1.03
    assert float((back[:, None] - v[None]).norm(dim=2).amin(1).max()) < 1e-12  # every template vertex is a moved mesh vertex
    hops = _hops_from(c.meshes, c.seam)
    assert torch.equal(c.strip_vertices, hops <= 2)
