"""The V-subproblem of the ADMM (thesis §2.2.3) in closed form, on coordinate-major data.

``J_V(V) = lam/2 |M_V (V - V_0)|² + <z, N(V)>`` (up to a constant) with ``z = rho2 - beta2 N``.
Its gradient is eq. 2.26: per face ``(v_i, v_j, v_k)`` in cyclic order, vertex ``v_i`` gets
``w x (v_k - v_j)`` with ``w = (z - <z, n> n) / |c|``, ``c = (v_j - v_i) x (v_k - v_i)``.

Along a search line ``V - s G`` every face's cross product is a quadratic in ``s``,
``c(s) = c0 + s c1 + s² c2``, so ``<z, n(s)>`` is a ratio of a quadratic and the square root
of a quartic: an Armijo trial (eq. 2.28) costs a few operations on per-face scalars instead
of a gather, a cross product and a normalisation of the trial vertices.

Layout: per-row vectors are stored coordinate-major, ``(3, N)`` with one contiguous row per
coordinate, so that dot and cross products are a handful of contiguous elementwise kernels
(on the CPU 2-3x faster than the same on ``(N, 3)`` rows). ``(N, 3)`` views of them are
column-major, the working layout of :func:`torchsurf.linalg.cg`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


def dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N,) dot products of coordinate-major vectors (3, N)."""
    return (a * b).sum(0)


def cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(3, N) cross products of coordinate-major vectors (3, N)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return torch.stack([torch.addcmul(a1 * b2, a2, b1, value=-1), torch.addcmul(a2 * b0, a0, b2, value=-1),
                        torch.addcmul(a0 * b1, a1, b0, value=-1)])


def inverse_length(sq: torch.Tensor) -> torch.Tensor:
    """``1 / sqrt(sq)``, and 0 where ``sq`` is 0 (a zero-area face has a zero normal)."""
    return torch.where(sq > 0, sq.clamp(min=torch.finfo(sq.dtype).tiny).rsqrt(), torch.zeros_like(sq))


class Gather:
    """Columns ``index`` of coordinate-major (3, N) data: one ``torch.gather`` with the index
    broadcast over the coordinates (as fast as a flat ``index_select``, without 3 index copies).

    Args:
        index: (M,) long column indices.
    """

    def __init__(self, index: torch.Tensor):
        self.index = index[None, :].expand(3, -1)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """(3, M) columns of ``x`` (3, n)."""
        return torch.gather(x, 1, self.index)


@dataclass(frozen=True)
class FaceFrame:
    """Edge vectors of every face, coordinate-major (3, F): ``e1 = v1 - v0``, ``e2 = v2 - v0``,
    ``cross = e1 x e2`` (twice the area times the unit normal), ``sq = |cross|²`` and
    ``inv = 1 / |cross|`` (F,) (0 on zero-area faces), and the unit ``normals`` (3, F) (zero on
    zero-area faces, as :func:`~torchsurf.ops.face_normals`)."""

    e1: torch.Tensor
    e2: torch.Tensor
    cross: torch.Tensor
    sq: torch.Tensor
    inv: torch.Tensor
    normals: torch.Tensor

    @classmethod
    def from_cross(cls, e1: torch.Tensor, e2: torch.Tensor, c: torch.Tensor) -> FaceFrame:
        sq = dot(c, c)
        inv = inverse_length(sq)
        return cls(e1, e2, c, sq, inv, c * inv)


class FaceCorners:
    """Gathers and scatters between vertices (3, V) and face corners (3, 3, F) of ``faces`` (F, 3)."""

    def __init__(self, faces: torch.Tensor, n_verts: int):
        self.n_faces, self.n_verts = faces.shape[0], n_verts
        self.corner_major = faces.t().reshape(-1)  # corner 0 of every face, then corner 1, corner 2
        self.gather = Gather(self.corner_major)

    def corners(self, x: torch.Tensor) -> torch.Tensor:
        """(3, 3, F) ``x`` (3, V) at corner k of face f in ``[:, k, f]``."""
        return self.gather(x).view(3, 3, self.n_faces)

    def edges(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(x1 - x0, x2 - x0)``, each (3, F), of vertex data ``x`` (3, V)."""
        p = self.corners(x)
        return p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]

    def frame(self, verts: torch.Tensor) -> FaceFrame:
        """The :class:`FaceFrame` of ``verts`` (3, V)."""
        e1, e2 = self.edges(verts)
        return FaceFrame.from_cross(e1, e2, cross(e1, e2))

    def scatter(self, corners: torch.Tensor) -> torch.Tensor:
        """(3, V) sums over the corners of every vertex of ``corners`` (3, 3, F)."""
        out = corners.new_zeros(3, self.n_verts)
        return out.index_add_(1, self.corner_major, corners.reshape(3, -1))


def normal_term_gradient(frame: FaceFrame, z: torch.Tensor, corners: FaceCorners) -> torch.Tensor:
    """(3, V) gradient of ``sum_f <z_f, n_f(V)>`` in the vertices (thesis eq. 2.26).

    Args:
        frame: the :class:`FaceFrame` of the vertices; z: (3, F); corners: their :class:`FaceCorners`.
    """
    n = frame.normals
    w = (z - dot(z, n) * n) * frame.inv
    a, b = cross(w, frame.e1), cross(w, frame.e2)
    # corner 0: w x (v2 - v1) = b - a; corner 1: w x (v0 - v2) = -b; corner 2: w x (v1 - v0) = a
    return corners.scatter(torch.stack([b - a, -b, a], dim=1))


@dataclass(frozen=True)
class SearchLine:
    """The faces along ``V - s G``: ``cross(s) = c0 + s c1 + s² c2``.

    Attributes:
        frame: the frame at ``s = 0``; g1, g2: (3, F) edge vectors of ``-G``.
        c1, c2: (3, F) the linear and quadratic terms of the cross product.
        zc: (3, F) ``<z, c_k>`` for k = 0, 1, 2; quartic: (5, F) coefficients of ``|cross(s)|²``
            in increasing powers.
    """

    frame: FaceFrame
    g1: torch.Tensor
    g2: torch.Tensor
    c1: torch.Tensor
    c2: torch.Tensor
    zc: torch.Tensor
    quartic: torch.Tensor

    @classmethod
    def along(cls, frame: FaceFrame, grad: torch.Tensor, corners: FaceCorners, z: torch.Tensor) -> SearchLine:
        """The line from ``frame`` along ``-grad`` (3, V) for the normal term's weights ``z`` (3, F)."""
        g1, g2 = corners.edges(-grad)
        c1 = cross(frame.e1, g2) + cross(g1, frame.e2)
        c2 = cross(g1, g2)
        c0 = frame.cross
        zc = torch.stack([dot(z, c0), dot(z, c1), dot(z, c2)])
        quartic = torch.stack([frame.sq, 2 * dot(c0, c1), dot(c1, c1) + 2 * dot(c0, c2), 2 * dot(c1, c2), dot(c2, c2)])
        return cls(frame, g1, g2, c1, c2, zc, quartic)

    def normal_term(self, s: torch.Tensor | float) -> torch.Tensor:
        """``<z, n(s)>`` per face for steps ``s``: a number, (F,) per face, or (K, F) for K
        steps at once (then (K, F))."""
        q, zc = self.quartic, self.zc
        sq = q[0] + s * (q[1] + s * (q[2] + s * (q[3] + s * q[4])))
        return (zc[0] + s * (zc[1] + s * zc[2])) * inverse_length(sq)

    def frame_at(self, s: torch.Tensor) -> FaceFrame:
        """The :class:`FaceFrame` at a per-face step ``s`` (F,)."""
        f = self.frame
        return FaceFrame.from_cross(f.e1 + s * self.g1, f.e2 + s * self.g2, f.cross + s * (self.c1 + s * self.c2))
