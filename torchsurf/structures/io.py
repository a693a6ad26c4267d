"""Reading and writing triangle-mesh files (OBJ, PLY, STL, OFF).

OBJ is parsed here, positions only and in file order (trimesh splits vertices along texture
seams, which changes the topology): numpy finds the vertex and face lines and their tokens over
the whole file at once and parses the numbers in C (``np.fromstring``); files the vectorised
parser does not cover (line continuations, indented lines, bytes it cannot parse) take the
line-by-line path, which also names the line of every error. The other formats go through
trimesh with ``process=False`` so vertex order is kept. Every failure is a :class:`~torchsurf.errors.MeshFileError` naming the
file (and the line, for OBJ). Writes are atomic and refuse to replace an existing file unless
``overwrite=True``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import InputError, MeshError, MeshFileError

FORMATS = (".obj", ".ply", ".stl", ".off")


def _check_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise MeshFileError(f"{p}: unsupported mesh format {p.suffix!r}; use one of {', '.join(FORMATS)}")
    return p


def _logical_lines(text: str):
    """(line number, line) pairs with backslash continuations joined."""
    pending, start = "", 0
    for lineno, line in enumerate(text.splitlines(), 1):
        if not pending:
            start = lineno
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        yield start, pending + line
        pending = ""
    if pending:
        yield start, pending


_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True
_TAGS = np.zeros(256, dtype=np.uint8)  # line kind by first byte: 1 vertex, 2 face
_TAGS[ord("v")], _TAGS[ord("f")] = 1, 2


def _read_obj(p: Path, triangulate: bool) -> tuple[np.ndarray, np.ndarray]:
    data = p.read_bytes()
    try:
        text = None if data.isascii() else data.decode()
    except UnicodeDecodeError as exc:
        raise MeshFileError(f"{p}: not a text OBJ file ({exc.reason} at byte {exc.start})") from None
    # the vectorised parser splits lines at \n only: anything else str.splitlines breaks at, or
    # a continuation, goes line by line
    simple = (b"\\" not in data and (b"\r" not in data or data.count(b"\r") == data.count(b"\r\n"))
              and not any(c in data for c in (b"\x0b", b"\x0c", b"\x1c", b"\x1d", b"\x1e"))
              and (text is None or not any(c in text for c in "\x85\u2028\u2029")))
    parsed = _parse_obj(p, data, triangulate) if simple else None
    if parsed is None:
        return _read_obj_lines(p, data.decode() if text is None else text, triangulate)
    return parsed


def _tokens(block: np.ndarray, line_start: np.ndarray, dtype) -> tuple[np.ndarray, np.ndarray] | None:
    """Numbers of the lines packed in ``block`` (uint8, each line ending in a newline, its tag
    already blanked) and the count per line; ``a/b/c`` keeps ``a``. None where a token is not
    a number of ``dtype`` (the caller then parses line by line)."""
    if not block.size:
        return np.zeros(0, dtype=dtype), np.zeros(0, dtype=np.int64)
    # bytes <= 32 separate tokens; a control byte numpy does not take for whitespace then
    # fails the parse below, so it never passes silently
    space = block <= 32
    token = np.empty_like(space)  # a token's first byte: not a space, after one
    token[0] = not space[0]
    np.greater(space[:-1], space[1:], out=token[1:])
    counts = np.add.reduceat(token.view(np.uint8), line_start, dtype=np.uint32).astype(np.int64)
    keep = None
    if (block == ord("/")).any():  # a/b/c: parse every field, keep each token's first
        slash = block == ord("/")
        if slash[token].any():  # a token starting with '/'
            return None
        sep = space | slash
        number = ~sep
        number[1:] &= sep[:-1]
        keep = token[number]
        block = np.where(slash, np.uint8(ord(" ")), block)
    del space, token
    try:
        values = np.fromstring(block.tobytes(), dtype=dtype, sep=" ")
    except ValueError:
        return None
    if values.size != (counts.sum() if keep is None else keep.size):
        return None
    return (values if keep is None else values[keep]), counts


def _raise_first(p: Path, problems: list[tuple[int, Exception]]) -> None:
    if problems:
        raise min(problems, key=lambda x: x[0])[1]


def _parse_obj(p: Path, data: bytes, triangulate: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """Vectorised OBJ parse of ``data`` (lines split at ``\\n``), or None where a line is
    indented or a token cannot be parsed (the line-by-line parser then reads the file)."""
    buf = np.frombuffer(data if data.endswith(b"\n") else data + b"\n", dtype=np.uint8)
    end = np.flatnonzero(buf == ord("\n"))
    start = np.empty_like(end)
    start[0], start[1:] = 0, end[:-1] + 1
    first = buf[start]
    if ((first == ord(" ")) | (first == ord("\t"))).any():
        return None
    # a vertex / face line is its tag, then whitespace or the end of the line
    tagged = _WHITESPACE[buf[np.minimum(start + 1, end)]] & (start < end)
    kind = np.where(tagged, _TAGS[first], 0)
    length = end - start + 1
    parts = []
    for tag in (1, 2):
        lines = np.flatnonzero(kind == tag)
        block = buf[np.repeat(kind == tag, length)]  # the tag's lines, back to back
        offset = np.cumsum(length[lines]) - length[lines]
        block[offset] = ord(" ")  # drop the tag
        parsed = _tokens(block, offset, np.float64 if tag == 1 else np.int64)
        if parsed is None:
            return None
        parts.append((lines, *parsed))
    (v_lines, v_values, v_counts), (f_lines, f_values, f_counts) = parts
    if not v_lines.size and not f_lines.size:
        raise MeshFileError(f"{p}: no vertices or faces found; not an OBJ mesh")
    problems = []
    short = np.flatnonzero(v_counts < 3)
    if short.size:
        b = short[0]
        problems.append((v_lines[b], MeshFileError(f"{p}:{v_lines[b] + 1}: vertex line has {v_counts[b]} "
                                                   f"coordinates, expected 3 (truncated file?)")))
    short = np.flatnonzero(f_counts < 3)
    if short.size:
        b = short[0]
        problems.append((f_lines[b], MeshFileError(f"{p}:{f_lines[b] + 1}: face has {f_counts[b]} vertices "
                                                   f"(truncated file?)")))
    triangles = np.maximum(f_counts - 2, 0)
    poly = np.flatnonzero(f_counts > 3)
    if poly.size and not triangulate:
        b = poly[0]
        problems.append((f_lines[b], MeshError("non_triangular_faces",
                                               f"{p}:{f_lines[b] + 1}: face with {f_counts[b]} vertices; pass "
                                               f"triangulate=True to fan-triangulate polygons",
                                               [int(triangles[:b].sum())])))
    _raise_first(p, problems)
    v_offset = np.cumsum(v_counts) - v_counts
    verts = v_values[v_offset[:, None] + np.arange(3)] if (v_counts != 3).any() else v_values.reshape(-1, 3)
    # OBJ is 1-based; negative indices count back from the last vertex read so far
    seen = np.searchsorted(v_lines, f_lines)  # vertices before each face line
    idx = np.where(f_values > 0, f_values - 1, np.repeat(seen, f_counts) + f_values)
    if not poly.size:
        return verts, idx.reshape(-1, 3)
    f_offset = np.cumsum(f_counts) - f_counts
    face = np.repeat(np.arange(f_lines.size), triangles)
    m = np.arange(face.size) - np.repeat(np.cumsum(triangles) - triangles, triangles) + 1
    base = f_offset[face]
    return verts, np.stack([idx[base], idx[base + m], idx[base + m + 1]], 1)


def _read_obj_lines(p: Path, text: str, triangulate: bool) -> tuple[np.ndarray, np.ndarray]:
    """The line-by-line OBJ parser (the reference of :func:`_parse_obj`)."""
    verts, faces = [], []
    for lineno, line in _logical_lines(text):
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "v":
            try:
                verts.append([float(t) for t in tok[1:4]])
            except ValueError:
                raise MeshFileError(f"{p}:{lineno}: unreadable vertex line {line.strip()!r}") from None
            if len(verts[-1]) != 3:
                raise MeshFileError(f"{p}:{lineno}: vertex line has {len(verts[-1])} coordinates, "
                                    f"expected 3 (truncated file?)")
        elif tok[0] == "f":
            try:
                idx = [int(t.split("/")[0]) for t in tok[1:]]
            except ValueError:
                raise MeshFileError(f"{p}:{lineno}: unreadable face line {line.strip()!r}") from None
            if len(idx) < 3:
                raise MeshFileError(f"{p}:{lineno}: face has {len(idx)} vertices (truncated file?)")
            # OBJ is 1-based; negative indices count back from the last vertex read so far.
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            if len(idx) > 3 and not triangulate:
                raise MeshError("non_triangular_faces",
                                f"{p}:{lineno}: face with {len(idx)} vertices; pass triangulate=True "
                                f"to fan-triangulate polygons", [len(faces)])
            faces.extend([idx[0], idx[m], idx[m + 1]] for m in range(1, len(idx) - 1))
    if not verts and not faces:
        raise MeshFileError(f"{p}: no vertices or faces found; not an OBJ mesh")
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def read_mesh(path: str | os.PathLike, triangulate: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Read one mesh file.

    Returns:
        verts: (V, 3) float64; faces: (F, 3) int64, 0-based, in file order.
    Raises:
        MeshFileError: missing, unreadable, truncated or non-mesh file.
        MeshError: polygons with more than three vertices and ``triangulate=False``.
    """
    p = _check_path(path)
    if not p.is_file():
        raise MeshFileError(f"{p}: no such file")
    if p.suffix.lower() == ".obj":
        return _read_obj(p, triangulate)
    mesh = load_trimesh(p)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def load_trimesh(path: str | os.PathLike):
    """One ``trimesh.Trimesh`` from a file, unprocessed (vertex order and attributes as stored).

    Raises:
        MeshFileError: missing, unreadable or non-mesh file.
    """
    import trimesh

    p = _check_path(path)
    if not p.is_file():
        raise MeshFileError(f"{p}: no such file")
    try:
        mesh = trimesh.load(str(p), process=False, force="mesh")
    except Exception as exc:  # trimesh raises many types for corrupt input
        raise MeshFileError(f"{p}: cannot read mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.vertices) == 0:
        raise MeshFileError(f"{p}: file holds no triangle mesh")
    return mesh


def write_mesh(path: str | os.PathLike, verts: np.ndarray, faces: np.ndarray, overwrite: bool = False,
               inputs: tuple = ()) -> Path:
    """Write ``verts`` (V, 3) and ``faces`` (F, 3) atomically; OBJ keeps full float64 precision."""
    p = _check_path(path)
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    with atomic_path(p, overwrite=overwrite, inputs=inputs) as tmp:
        if p.suffix.lower() == ".obj":
            with open(tmp, "w") as fh:
                np.savetxt(fh, verts, fmt="v %.17g %.17g %.17g")
                np.savetxt(fh, faces + 1, fmt="f %d %d %d")
        else:
            import trimesh

            trimesh.Trimesh(verts, faces, process=False).export(str(tmp))
    return p.resolve()


def read_index_mask(path: str | os.PathLike, n: int, what: str = "vertex", owner: str = "mesh") -> np.ndarray:
    """(n,) bool mask from a file of 0-based ``what`` indices (of the ``owner`` mesh, named in
    errors): text (whitespace separated) or ``.npy`` (an index array, or a bool mask of length ``n``).

    Raises:
        InputError: unreadable file, wrong dtype or shape, no index, or one outside ``[0, n)``.
    """
    p = Path(path)
    try:
        ids = np.load(p, allow_pickle=False) if p.suffix.lower() == ".npy" else np.loadtxt(p, dtype=np.int64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise InputError(f"{p}: cannot read {what} indices ({exc})") from None
    if ids.dtype == bool:
        if ids.shape != (n,):
            raise InputError(f"{p}: a bool {what} mask must have one entry per {owner} {what} ({n}), "
                             f"got shape {ids.shape}")
        return ids
    if ids.dtype.kind not in "iu" or ids.ndim != 1:
        raise InputError(f"{p}: expected 0-based {what} indices (integers) or a bool mask, got "
                         f"{ids.dtype} of shape {ids.shape}")
    if ids.size == 0 or ids.min() < 0 or ids.max() >= n:
        raise InputError(f"{p}: {what} indices must lie in [0, {n}) (0-based)")
    mask = np.zeros(n, dtype=bool)
    mask[ids.astype(np.int64)] = True
    return mask
