"""The vectorised OBJ parser reads every file as the line-by-line parser it replaced did (same
arrays, same typed error and message)."""

import numpy as np
import pytest
from topology_reference import _read_obj as old_read_obj

from torchsurf.errors import MeshError, MeshFileError
from torchsurf.structures import icosphere, read_mesh, write_mesh
from torchsurf.structures.io import _parse_obj

QUAD = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
FILES = {
    "plain": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    "no final newline": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3",
    "crlf": "v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 3\r\n",
    "comments, groups, normals, uvs": "# made by hand\nmtllib a.mtl\no thing\nv 0 0 0\nvn 0 0 1\nvt 0 0\n"
                                      "v 1 0 0\nv 0 1 0\nvt 1 0\nvt 0 1\ng part\nusemtl m\ns off\n\n"
                                      "f 1/1/1 2/2/1 3/3/1\nl 1 2\n",
    "slash forms": QUAD + "f 1//1 2//1 3//1\nf 1/1 3/2 4/3\n",
    "negative indices": QUAD + "f -4 -3 -2\nv 2 2 2\nf -1 -2 -3\n",
    "zero index": QUAD + "f 0 1 2\n",
    "vertex colour and w": "v 0 0 0 1\nv 1 0 0 0.5 0.5 0.5\nv 0 1 0\nf 1 2 3\n",
    "tabs and trailing spaces": "v\t0 0 0  \nv 1\t0 0\nv 0 1 0\t\nf 1 2 3 \n",
    "exponents and signs": "v -1e-3 +2.5E2 .5\nv 1. -0 0\nv 0 1 3\nf 1 2 3\n",
    "polygons": QUAD + "v 2 0 0\nf 1 2 3 4\nf 1 2 5\nf 5 4 3 2 1\n",
    "interleaved": "v 0 0 0\nf 1 2 3\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 2 4 3\n",
    "utf-8 comment": "# caf\u00e9 \u00a9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    "indented": "  v 0 0 0\nv 1 0 0\n v 0 1 0\nf 1 2 3\n",
    "continuation": "v 0 0 \\\n 0\nv 1 0 0\nv 0 1 0\nf 1 2 \\\n3\n",
    "underscore number": "v 1_0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    "nan": "v nan 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n",
    # errors
    "truncated vertex": "v 0 0 0\nv 1 0 0\nv 0 1",
    "truncated face": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2",
    "first error wins": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 4\nv 1 1\n",
    "first error wins 2": "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
    "bare tag": "v 0 0 0\nv\nv 0 1 0\nf 1 2 3\n",
    "unreadable vertex": "v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n",
    "unreadable face": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2.5 3\n",
    "face token starting with slash": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf /1 2 3\n",
    "vertex with trailing comment": "v 0 0 0 # origin\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    "not a mesh": "hello world\nthis is not a mesh\n",
    "empty": "",
}


def _outcome(read, path, triangulate):
    try:
        v, f = read(path, triangulate)
        return "ok", v.tolist(), f.tolist()
    except (MeshFileError, MeshError) as exc:
        return type(exc).__name__, str(exc), getattr(exc, "indices", None)


@pytest.mark.parametrize("name", list(FILES))
@pytest.mark.parametrize("triangulate", [False, True])
def test_obj_reads_as_the_line_parser(tmp_path, name, triangulate):
    path = tmp_path / "m.obj"
    path.write_bytes(FILES[name].encode())
    got, want = _outcome(read_mesh, path, triangulate), _outcome(old_read_obj, path, triangulate)
    if want[0] == "ok":  # nan != nan: compare as arrays
        assert got[0] == "ok" and np.array_equal(got[1], want[1], equal_nan=True) and got[2] == want[2]
    else:
        assert got == want


@pytest.mark.parametrize("name", ["plain", "slash forms", "negative indices", "polygons", "interleaved",
                                  "vertex colour and w", "crlf", "utf-8 comment"])
def test_vectorised_path_covers_the_common_files(tmp_path, name):
    """These files never fall back to the line parser (they would still read right if they did)."""
    data = FILES[name].encode()
    assert _parse_obj(tmp_path / "m.obj", data, triangulate=True) is not None


def test_fallback_cases_do_fall_back(tmp_path):
    for name in ("indented", "unreadable vertex", "unreadable face", "face token starting with slash"):
        assert _parse_obj(tmp_path / "m.obj", FILES[name].encode(), triangulate=False) is None, name


def test_written_icosphere_reads_back_exactly(tmp_path):
    v, f = icosphere(3)
    path = write_mesh(tmp_path / "s.obj", v.numpy(), f.numpy())
    v2, f2 = read_mesh(path)
    assert np.array_equal(v2, v.numpy()) and np.array_equal(f2, f.numpy())
    assert v2.dtype == np.float64 and f2.dtype == np.int64
