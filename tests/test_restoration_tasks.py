"""Hole filling and completion end to end (pre-processing + ADMM), thesis §2.3 / spec §3."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
import torch
from conftest import MESH_DIR
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from torchsurf.errors import InputError
from torchsurf.ops import corner_angles, dihedral_angles, edge_lengths, face_normals
from torchsurf.restoration import complete, fill_holes, load_params
from torchsurf.restoration.completion import fandisk_corner_example
from torchsurf.restoration.holes import cut_hole
from torchsurf.restoration.metrics import point_surface_distance
from torchsurf.structures import Meshes, icosphere

FAST = {"max_iter": 40}


def _load(name):
    path = MESH_DIR / name
    if not path.is_file():
        pytest.skip(f"shared mesh {path} absent")
    return Meshes.load(path)


def _far_from_creases(mesh, ebar, clearance):
    """A vertex farther than ``clearance`` mean edges from any edge sharper than 30° or border."""
    v, topo = mesh.verts_packed(), mesh.topology
    marked = topo.is_boundary_vertex.clone()
    marked[topo.edges[dihedral_angles(v, topo) > math.radians(30)].reshape(-1)] = True
    dist = torch.as_tensor(cKDTree(v[marked].numpy()).query(v.numpy())[0]) if marked.any() else torch.full((v.shape[0],), 1e9)
    return int(torch.where(topo.is_referenced, dist, -1.0).argmax()) if clearance is None else \
        int(torch.nonzero((dist > clearance * ebar) & topo.is_referenced)[0])


def _check_fill(mesh, center, radius):
    cut = cut_hole(mesh, center, radius)
    n_loops = len(cut.meshes.topology.boundary_loops)
    out = fill_holes(cut.meshes, load_params("fill-holes", FAST), loops=cut.loops)
    result = out.result.meshes
    v, f = result.verts_packed(), result.faces_packed()
    # closed where the hole was: one loop fewer, every other loop kept
    assert len(result.topology.boundary_loops) == n_loops - len(cut.loops)
    # filled vertices near the removed surface: within 2% of its bounding-box diagonal
    diag = float((cut.removed_verts.max(0).values - cut.removed_verts.min(0).values).norm())
    dist = point_surface_distance(v[out.filling.patch_vertices], cut.removed_verts, cut.removed_faces)
    assert float(dist.max()) < 0.02 * diag
    # no flipped or degenerate face anywhere: patch normals agree with the original surface's,
    # no fold between neighbours, no sliver
    patch = out.filling.patch_faces
    centroid = v[f[patch]].mean(1)
    near = torch.as_tensor(cKDTree(cut.removed_verts[cut.removed_faces].mean(1).numpy()).query(centroid.numpy())[1])
    ref = face_normals(cut.removed_verts, cut.removed_faces)[near]
    assert float((face_normals(v, f)[patch] * ref).sum(1).min()) > 0.5
    fold = dihedral_angles(v, result.topology)
    assert float(fold[torch.isfinite(fold)].max()) < math.radians(150)
    assert float(corner_angles(v, f)[patch].min()) > math.radians(5)
    Meshes(v, f)  # validates: no zero-area face, manifold, consistently oriented
    return out


def test_fill_sphere_hole():
    v, f = icosphere(4)
    out = _check_fill(Meshes(v, f), 0, 0.45)
    r = out.result.meshes.verts_packed()[out.filling.patch_vertices].norm(dim=1)
    assert float((r - 1).abs().max()) < 0.01


@pytest.mark.data
def test_fill_fandisk_hole():
    mesh = _load("fandisk.obj")
    ebar = float(edge_lengths(mesh.verts_packed(), mesh.topology.edges).mean())
    _check_fill(mesh, _far_from_creases(mesh, ebar, 7), 5 * ebar)


@pytest.mark.data
def test_fill_bunny_hole():
    mesh = _load("stanford-bunny.obj")
    ebar = float(edge_lengths(mesh.verts_packed(), mesh.topology.edges).mean())
    _check_fill(mesh, _far_from_creases(mesh, ebar, None), 8 * ebar)


def _crease_crossings(out, degrees=45.0):
    """Creases crossing the seam strip: connected sets of strip edges sharper than ``degrees``
    that touch both the kept mesh and the template interior; also their dihedral angles."""
    res, merge = out.result.meshes, out.merge
    topo = res.topology
    ang = torch.rad2deg(dihedral_angles(res.verts_packed(), topo)).numpy()
    keep = (ang > degrees) & merge.strip_edges.numpy()
    e = topo.edges.numpy()[keep]
    n = res.verts_packed().shape[0]
    _, label = connected_components(sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    on = np.zeros(n, dtype=bool)
    on[e.reshape(-1)] = True
    strip, template = merge.strip_vertices.numpy(), merge.template_vertices.numpy()
    outside = set(label[on & ~strip & ~template])
    inside = set(label[on & ~strip & template])
    return len(outside & inside), ang[keep]


@pytest.mark.data
def test_completion_fandisk_corner_keeps_creases_continuous():
    """Fig. 2.11: a shifted, larger corner template; the adaptive strip mask carries the sharp
    edges of the mesh across the seam into the template's, the all-smooth mask weakens them."""
    ex = fandisk_corner_example(_load("fandisk.obj"))
    params = load_params("complete", {"max_iter": 60})
    runs = {strip: complete(ex.cut.meshes, ex.patch, params, loop=ex.cut.loops[0], strip=strip)
            for strip in ("adaptive", "smooth")}
    crossings, angles = _crease_crossings(runs["adaptive"])
    assert crossings >= 2 and float(np.median(angles)) > 60
    _, smooth_angles = _crease_crossings(runs["smooth"])
    assert smooth_angles.size < 0.7 * angles.size
    merged = runs["adaptive"].merge.meshes
    assert len(merged.topology.boundary_loops) == 0


def test_complete_rejects_unknown_strip_mask():
    v, f = icosphere(2)
    with pytest.raises(InputError, match="strip must be one of"):
        complete(Meshes(v, f), Meshes(v, f), strip="crisp")
