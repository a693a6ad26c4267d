"""Every kind of bad input gets a typed error naming the problem and where it is."""

import pytest
import torch

from conftest import run_cli, two_tetrahedra_sharing_vertex
from torchsurf.errors import MeshError, MeshFileError, TorchsurfError
from torchsurf.structures import Meshes, grid, icosphere, read_mesh


def _raises(problem, v, f, match=None, **kw):
    with pytest.raises(MeshError) as info:
        Meshes(v, f, **kw)
    assert info.value.problem == problem
    if match:
        assert match in str(info.value)
    return info.value


def test_no_faces():
    _raises("no_faces", torch.rand(4, 3), torch.zeros(0, 3, dtype=torch.long), "no faces")


def test_non_triangular_faces():
    _raises("non_triangular_faces", torch.rand(4, 3), torch.tensor([[0, 1, 2, 3]]), "triangles")


def test_float_faces():
    _raises("bad_faces", torch.rand(4, 3), torch.tensor([[0.0, 1.0, 2.0]]), "integers")


def test_index_out_of_range_names_faces():
    v, f = icosphere(1)
    f = f.clone()
    f[5, 1] = v.shape[0] + 3
    f[9, 0] = -1
    err = _raises("index_out_of_range", v, f, "faces 5, 9")
    assert err.indices == [5, 9]


def test_non_finite_coordinates():
    v, f = icosphere(1)
    v = v.clone()
    v[7, 2] = float("nan")
    v[11, 0] = float("inf")
    assert _raises("non_finite_vertices", v, f, "vertices 7, 11").indices == [7, 11]


def test_zero_area_faces():
    v, f = grid(4, 4)
    v = v.clone()
    v[5] = (v[4] + v[9]) / 2  # on the diagonal of face (4, 9, 5): that face collapses
    err = _raises("degenerate_faces", v, f, "zero-area faces")
    area = torch.linalg.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]).norm(dim=1)
    assert err.indices == torch.nonzero(area < 1e-12).reshape(-1).tolist()
    Meshes(v, f, allow=("degenerate_faces",))  # accepted when allowed


def test_repeated_vertex_in_face():
    v, f = icosphere(1)
    f = f.clone()
    f[3, 2] = f[3, 0]
    _raises("repeated_face_vertices", v, f, "faces 3")


def test_non_manifold_edge():
    v = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], dtype=torch.float64)
    f = torch.tensor([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    err = _raises("non_manifold_edges", v, f, "more than two faces")
    assert err.indices == [0]  # edge (0, 1) is the first edge


def test_non_manifold_vertex_bowtie():
    v, f = two_tetrahedra_sharing_vertex()
    err = _raises("non_manifold_vertices", v, f, "vertices 0")
    assert err.indices == [0]


def test_non_manifold_vertex_open_fans():
    # two triangles touching at a single vertex
    v = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], dtype=torch.float64)
    f = torch.tensor([[0, 1, 2], [0, 3, 4]])
    assert _raises("non_manifold_vertices", v, f).indices == [0]


def test_inconsistent_orientation():
    v, f = icosphere(1)
    f = f.clone()
    f[4] = f[4].flip(0)
    err = _raises("inconsistent_orientation", v, f, "same direction")
    assert len(err.indices) == 3


def test_batch_error_names_mesh():
    v, f = icosphere(1)
    bad = f.clone()
    bad[0] = bad[0].flip(0)
    with pytest.raises(MeshError, match="mesh 1:"):
        Meshes([v, v], [f, bad])


def test_errors_are_torchsurf_and_value_errors():
    with pytest.raises(TorchsurfError):
        Meshes(torch.rand(3, 2), torch.tensor([[0, 1, 2]]))
    with pytest.raises(ValueError):
        Meshes(torch.rand(3, 2), torch.tensor([[0, 1, 2]]))


# ---- files -------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    with pytest.raises(MeshFileError, match="no such file"):
        read_mesh(tmp_path / "nope.obj")


def test_unsupported_format(tmp_path):
    (tmp_path / "a.xyz").write_text("1 2 3\n")
    with pytest.raises(MeshFileError, match="unsupported mesh format"):
        read_mesh(tmp_path / "a.xyz")


def test_binary_garbage_obj(tmp_path):
    p = tmp_path / "g.obj"
    p.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(MeshFileError, match="not a text OBJ"):
        read_mesh(p)


def test_truncated_obj_vertex_and_face(tmp_path):
    p = tmp_path / "t.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1")
    with pytest.raises(MeshFileError, match=r"t.obj:3: vertex line has 2 coordinates"):
        read_mesh(p)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2")
    with pytest.raises(MeshFileError, match=r"t.obj:4: face has 2 vertices"):
        read_mesh(p)


def test_non_mesh_text_file(tmp_path):
    p = tmp_path / "n.obj"
    p.write_text("hello world\nthis is not a mesh\n")
    with pytest.raises(MeshFileError, match="not an OBJ mesh"):
        read_mesh(p)


def test_obj_polygons(tmp_path):
    p = tmp_path / "q.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    with pytest.raises(MeshError, match="q.obj:5: face with 4 vertices"):
        read_mesh(p)
    v, f = read_mesh(p, triangulate=True)
    assert f.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_obj_out_of_range_index_names_file(tmp_path):
    p = tmp_path / "r.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(MeshError, match=r"r.obj: 1 faces index vertices outside"):
        Meshes.load(p)


def test_truncated_binary_ply(tmp_path):
    v, f = icosphere(1)
    p = tmp_path / "b.ply"
    Meshes(v, f).save(p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(MeshFileError, match="b.ply"):
        read_mesh(p)


def test_point_cloud_ply_is_not_a_mesh(tmp_path):
    p = tmp_path / "pc.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n0 0 0\n1 1 1\n")
    with pytest.raises((MeshFileError, MeshError)):
        Meshes.load(p)


# ---- CLI -------------------------------------------------------------------------------
def test_cli_info_json(tmp_path):
    import json

    p = tmp_path / "s.obj"
    Meshes(*icosphere(2)).save(p)
    r = run_cli("info", p, "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["faces"] == 320 and s["euler_characteristic"] == 2 and s["genus"] == 0 and s["closed"]


@pytest.mark.parametrize("content,needle", [
    ("v 0 0 0\nv 1 0", "vertex line has 2 coordinates"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "index vertices outside"),
])
def test_cli_bad_input_exit_2_one_line(tmp_path, content, needle):
    p = tmp_path / "bad.obj"
    p.write_text(content)
    r = run_cli("info", p)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


def test_cli_invalid_mesh_reports_and_exits_2(tmp_path):
    v, f = two_tetrahedra_sharing_vertex()
    p = tmp_path / "bowtie.obj"
    Meshes(v, f, validate=False).save(p)
    r = run_cli("info", p)
    assert r.returncode == 2 and "non-manifold vertices" in r.stdout
    assert len(r.stderr.strip().splitlines()) == 1
    assert run_cli("info", p, "--allow", "non_manifold_vertices").returncode == 0


def test_unknown_allow_name_is_an_error():
    v, f = icosphere(1)
    with pytest.raises(TorchsurfError, match=r"allow names unknown defects \['degenerate'\]"):
        Meshes(v, f, allow=("degenerate",))


def test_cli_unknown_allow_name(tmp_path):
    p = tmp_path / "s.obj"
    Meshes(*icosphere(1)).save(p)
    r = run_cli("info", p, "--allow", "bowtie")
    assert r.returncode == 2 and "unknown defects ['bowtie']" in r.stderr
