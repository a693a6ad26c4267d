"""Reading and writing triangle-mesh files (OBJ, PLY, STL, OFF).

OBJ is parsed here, positions only and in file order (trimesh splits vertices along texture
seams, which changes the topology); the other formats go through trimesh with ``process=False``
so vertex order is kept. Every failure is a :class:`~torchsurf.errors.MeshFileError` naming the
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


def _read_obj(p: Path, triangulate: bool) -> tuple[np.ndarray, np.ndarray]:
    verts, faces = [], []
    try:
        text = p.read_text(errors="strict")
    except UnicodeDecodeError as exc:
        raise MeshFileError(f"{p}: not a text OBJ file ({exc.reason} at byte {exc.start})") from None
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
