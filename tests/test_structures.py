import numpy as np
import pytest
import torch
import trimesh

from torchsurf.errors import InputError
from torchsurf.structures import Meshes, icosphere, read_mesh, torus


def _batch(device="cpu"):
    a, b = icosphere(1), torus(8, 5)
    return Meshes([a[0], b[0]], [a[1], b[1]], device=device), tuple((v.to(device), f.to(device)) for v, f in (a, b))


def test_packed_list_padded_views(device):
    m, (a, b) = _batch(device)
    assert len(m) == 2 and m.device.type == device and m.faces_packed().device.type == device
    assert m.verts_packed().shape == (a[0].shape[0] + b[0].shape[0], 3)
    assert m.num_verts_per_mesh().tolist() == [a[0].shape[0], b[0].shape[0]]
    assert torch.equal(m.faces_packed()[a[1].shape[0]:], b[1] + a[0].shape[0])
    assert torch.equal(m.verts_list()[1], b[0])
    pv, pf = m.verts_padded(), m.faces_padded()
    assert pv.shape == (2, max(a[0].shape[0], b[0].shape[0]), 3)
    assert (pf[0, a[1].shape[0]:] == -1).all() or a[1].shape[0] == pf.shape[1]
    assert torch.equal(pf[1, : b[1].shape[0]], b[1])
    assert torch.equal(m[1].verts_packed(), b[0])


def test_default_dtype_and_to(device):
    v, f = icosphere(1)
    m = Meshes(v.float().numpy(), f.numpy())
    assert m.dtype == torch.float64
    m32 = m.to(device, dtype=torch.float32)
    assert m32.dtype == torch.float32 and m32.faces_packed().dtype == torch.long
    assert {t.device.type for t in (m32.verts_packed(), m32.faces_packed(), m32.vertex_ptr, m32.topology.edges)} \
        == {device}
    back = m32.to("cpu", torch.float64)
    assert torch.equal(back.faces_packed(), m.faces_packed()) and torch.equal(back.verts_packed(), v.float().double())


def test_with_verts_shares_topology_and_keeps_grad(device):
    m, _ = _batch(device)
    t = m.topology
    v = m.verts_packed().clone().requires_grad_()
    m2 = m.with_verts(v)
    assert m2.topology is t and m2.verts_packed().requires_grad
    with pytest.raises(InputError, match="shape"):
        m.with_verts(v[:-1])
    with pytest.raises(InputError, match="new vertices are on meta"):
        m.with_verts(v.detach().to("meta"))


def test_trimesh_roundtrip():
    tm = trimesh.creation.icosphere(2)
    m = Meshes.from_trimesh(tm)
    back = m.to_trimesh()[0]
    assert np.array_equal(back.faces, tm.faces) and np.allclose(back.vertices, tm.vertices)


@pytest.mark.parametrize("ext", [".obj", ".ply", ".stl", ".off"])
def test_file_roundtrip(tmp_path, ext, device):
    v, f = icosphere(1)
    m = Meshes(v, f, device=device)
    path = tmp_path / f"s{ext}"
    m.save(path)
    v2, f2 = read_mesh(path)
    if ext == ".stl":  # STL stores triangle soups; trimesh keeps them unmerged
        assert np.allclose(v2[f2], v[f].numpy(), atol=1e-6)
    else:
        assert np.array_equal(f2, f.numpy())
        assert np.allclose(v2, v.numpy(), atol=0 if ext == ".obj" else 1e-6)
    loaded = Meshes.load([path, path], validate=ext != ".stl")
    assert len(loaded) == 2


def test_save_is_atomic_and_never_clobbers(tmp_path):
    v, f = icosphere(1)
    m = Meshes(v, f)
    path = tmp_path / "a.obj"
    m.save(path)
    before = path.read_bytes()
    with pytest.raises(InputError, match="exists"):
        m.save(path)
    assert path.read_bytes() == before
    with pytest.raises(InputError, match="one of the inputs"):
        m.save(path, overwrite=True, inputs=(path,))
    m.with_verts(m.verts_packed() * 2).save(path, overwrite=True)
    assert path.read_bytes() != before
    assert [p.name for p in tmp_path.iterdir()] == ["a.obj"]  # no temporaries left behind


def test_drop_unreferenced(device):
    v, f = icosphere(1)
    v = torch.cat([v[:3], torch.ones(2, 3, dtype=torch.float64), v[3:]]).to(device)
    f = torch.where(f >= 3, f + 2, f).to(device)
    m = Meshes(v, f)
    assert m.reports[0].warnings[0].indices == [3, 4]
    clean = m.drop_unreferenced()
    assert clean.verts_packed().shape[0] == v.shape[0] - 2
    assert torch.equal(clean.verts_packed()[clean.faces_packed()], v[f])
    assert not clean.reports[0].problems
