"""Per-face, per-corner, per-edge and per-vertex geometry (differentiable in the vertices).

Functions take packed tensors — ``verts`` (V, 3) and ``faces`` (F, 3) with global indices — so
they work unchanged on a whole :class:`~torchsurf.structures.Meshes` batch.
Corner ``c`` of face ``f`` is ``faces[f, c]``; its two edges are ``a = v[c+1] - v[c]`` and
``b = v[c+2] - v[c]``.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..structures.meshes import Meshes, check_meshes
from ..structures.topology import Topology, next_corner, prev_corner
from .cotan import cotangent_kernel


def check_verts_faces(verts, faces, where: str) -> None:
    """Raise :class:`InputError` unless ``verts`` is (V, 3) floating and ``faces`` (F, 3) integer
    indices into it on the same device (one min/max pass over the faces, one host sync)."""
    if not isinstance(verts, torch.Tensor) or verts.ndim != 2 or verts.shape[1] != 3 or not verts.is_floating_point():
        raise InputError(f"{where}: verts must be a floating (V, 3) tensor, got "
                         f"{tuple(verts.shape) if isinstance(verts, torch.Tensor) else type(verts).__name__}")
    if not isinstance(faces, torch.Tensor) or faces.ndim != 2 or faces.shape[1] != 3 \
            or faces.is_floating_point() or faces.dtype == torch.bool:
        raise InputError(f"{where}: faces must be an integer (F, 3) tensor, got "
                         f"{tuple(faces.shape) if isinstance(faces, torch.Tensor) else type(faces).__name__}")
    if faces.device != verts.device:
        raise InputError(f"{where}: verts on {verts.device} but faces on {faces.device}")
    if faces.numel():
        lo, hi = torch.stack(torch.aminmax(faces)).tolist()
        if lo < 0 or hi >= verts.shape[0]:
            raise InputError(f"{where}: faces index vertices outside [0, {verts.shape[0]})")


def _safe_sqrt(sq: torch.Tensor) -> torch.Tensor:
    """``sqrt`` of a squared norm with a zero (not NaN) gradient at zero."""
    return torch.where(sq > 0, sq.clamp(min=torch.finfo(sq.dtype).tiny).sqrt(), torch.zeros_like(sq))


def _safe_norm(x: torch.Tensor, dim: int = -1, keepdim: bool = False) -> torch.Tensor:
    """Euclidean norm with a zero (not NaN) gradient at zero."""
    return _safe_sqrt((x * x).sum(dim, keepdim=keepdim))


def rowdot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N,) row-wise dot product of (N, 3) tensors (columns summed explicitly: several times
    faster than ``(a * b).sum(1)`` on the CPU for three columns)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def gather_rows(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[index]`` for a long ``index`` of any shape (``index_select`` is ~2x faster than
    advanced indexing on contiguous CPU tensors, and much slower on strided ones)."""
    if not x.is_contiguous():
        return x[index]
    return x.index_select(0, index.reshape(-1)).view(*index.shape, *x.shape[1:])


def face_corners(verts: torch.Tensor, faces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Corner edge vectors: ``a[f,c] = v_{c+1} - v_c`` and ``b[f,c] = v_{c+2} - v_c``, (F, 3, 3)."""
    p = gather_rows(verts, faces)  # (F, 3 corners, 3 xyz)
    return next_corner(p) - p, prev_corner(p) - p


def face_cross(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F, 3) un-normalised normals ``(v1 - v0) x (v2 - v0)``; length = twice the area."""
    p = gather_rows(verts, faces)
    return torch.linalg.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], dim=1)


def face_areas(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F,) triangle areas."""
    check_verts_faces(verts, faces, "face_areas")
    return 0.5 * _safe_norm(face_cross(verts, faces))


def face_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F, 3) unit normals (thesis (1.19)), right-handed in the face order; zero for
    zero-area faces."""
    check_verts_faces(verts, faces, "face_normals")
    n = face_cross(verts, faces)
    length = _safe_norm(n, keepdim=True)
    return torch.where(length > 0, n / length.clamp(min=torch.finfo(n.dtype).tiny), torch.zeros_like(n))


def corner_angles(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F, 3) interior angle at each corner, ``atan2(|a x b|, a . b)`` (stable near 0 and pi)."""
    check_verts_faces(verts, faces, "corner_angles")
    a, b = face_corners(verts, faces)
    return torch.atan2(_safe_norm(torch.linalg.cross(a, b, dim=-1)), (a * b).sum(-1))


def corner_cotangents(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(F, 3) cotangent of the angle at each corner; zero on zero-area faces
    (see :func:`~torchsurf.ops.cotan.cotangent_kernel`)."""
    check_verts_faces(verts, faces, "corner_cotangents")
    return 2 * cotangent_kernel(verts.T.contiguous(), faces.T.contiguous())[0].T


def edge_lengths(verts: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """(E,) lengths of ``edges`` (E, 2)."""
    return _safe_norm(verts[edges[:, 0]] - verts[edges[:, 1]])


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor, weighting: str = "area") -> torch.Tensor:
    """(V, 3) unit vertex normals: normalised sum of incident face normals (thesis §1.2.2).

    Args:
        weighting: ``"area"`` (face area; the robust default), ``"uniform"`` (every face 1) or
            ``"angle"`` (the face's angle at the vertex). Zero-area faces contribute nothing;
            isolated vertices get a zero normal.
    """
    check_verts_faces(verts, faces, "vertex_normals")
    n = face_normals(verts, faces)
    if weighting == "area":
        contrib = face_cross(verts, faces)[:, None, :].expand(-1, 3, -1)
    elif weighting == "uniform":
        contrib = n[:, None, :].expand(-1, 3, -1)
    elif weighting == "angle":
        contrib = corner_angles(verts, faces)[..., None] * n[:, None, :]
    else:
        raise InputError(f"weighting must be 'area', 'uniform' or 'angle', got {weighting!r}")
    acc = torch.zeros_like(verts).index_add(0, faces.reshape(-1), contrib.reshape(-1, 3))
    length = _safe_norm(acc, keepdim=True)
    return torch.where(length > 0, acc / length.clamp(min=torch.finfo(acc.dtype).tiny), torch.zeros_like(acc))


def dihedral_angles(verts: torch.Tensor, topo: Topology) -> torch.Tensor:
    """(E,) angle between the normals of the two faces of each edge, in ``[0, pi]``
    (0 = flat); NaN on boundary edges. The sharp-edge mask of ch. 2 thresholds this at 30°."""
    n = face_normals(verts, topo.faces)
    ef = topo.edge_faces
    na, nb = n[ef[:, 0]], n[ef[:, 1].clamp(min=0)]
    ang = torch.atan2(_safe_norm(torch.linalg.cross(na, nb, dim=-1)), (na * nb).sum(-1))
    return torch.where(ef[:, 1] >= 0, ang, torch.full_like(ang, float("nan")))


def mean_edge_length(verts: torch.Tensor, topo: Topology, edge_batch: torch.Tensor | None = None,
                     n_meshes: int = 1) -> torch.Tensor:
    """(B,) mean edge length per mesh (``edge_batch`` (E,) gives each edge's mesh)."""
    length = edge_lengths(verts, topo.edges)
    if edge_batch is None:
        return length.mean().reshape(1)
    return per_mesh_mean(length, edge_batch, n_meshes)


def per_mesh_mean(values: torch.Tensor, index: torch.Tensor, n_meshes: int) -> torch.Tensor:
    """(B,) mean of ``values`` (N,) grouped by mesh ``index`` (N,); 0 for an empty mesh."""
    total = values.new_zeros(n_meshes).index_add(0, index, values)
    return total / torch.bincount(index, minlength=n_meshes).clamp(min=1)


def obtuse_fraction(meshes: Meshes) -> torch.Tensor:
    """(B,) fraction of each mesh's faces with an obtuse angle: where cotangent weights can go
    negative and the Laplacian stops being an M-matrix (spec pitfall 1)."""
    check_meshes(meshes, "obtuse_fraction")
    obtuse = (corner_cotangents(meshes.verts_packed(), meshes.faces_packed()) < 0).any(1)
    return per_mesh_mean(obtuse.double(), meshes.face_batch, len(meshes))
