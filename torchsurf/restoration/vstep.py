"""The V-subproblem of the ADMM (thesis §2.2.3) in closed form.

``J_V(V) = lam/2 |M_V (V - V_0)|² + <z, N(V)>`` (up to a constant) with ``z = rho2 - beta2 N``.
Its gradient is eq. 2.26: per face ``(v_i, v_j, v_k)`` in cyclic order, vertex ``v_i`` gets
``w x (v_k - v_j)`` with ``w = (z - <z, n> n) / |c|``, ``c = (v_j - v_i) x (v_k - v_i)``.

Along a search line ``V - s G`` every face's cross product is a quadratic in ``s``,
``c(s) = c0 + s c1 + s² c2``, so ``<z, n(s)>`` is a ratio of a quadratic and the square root
of a quartic: the Armijo trials (eq. 2.28) then cost a few operations on per-face scalars
instead of a gather, a cross product and a normalisation of the trial vertices each.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..ops.geometry import gather_rows, rowdot


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.linalg.cross(a, b, dim=-1)


def _inverse_length(sq: torch.Tensor) -> torch.Tensor:
    """``1 / sqrt(sq)``, and 0 where ``sq`` is 0 (a zero-area face has a zero normal)."""
    return torch.where(sq > 0, sq.clamp(min=torch.finfo(sq.dtype).tiny).rsqrt(), torch.zeros_like(sq))


@dataclass(frozen=True)
class FaceFrame:
    """Edge vectors of every face: ``e1 = v1 - v0``, ``e2 = v2 - v0`` and ``cross = e1 x e2``
    (twice the area times the unit normal), each (F, 3)."""

    e1: torch.Tensor
    e2: torch.Tensor
    cross: torch.Tensor

    @classmethod
    def of(cls, verts: torch.Tensor, faces: torch.Tensor) -> FaceFrame:
        """The frame of ``verts`` (V, 3) on ``faces`` (F, 3)."""
        p = gather_rows(verts, faces)
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        return cls(e1, e2, _cross(e1, e2))

    def normals(self) -> torch.Tensor:
        """(F, 3) unit normals (zero on zero-area faces), as :func:`~torchsurf.ops.face_normals`."""
        return self.cross * _inverse_length(rowdot(self.cross, self.cross))[:, None]


def normal_term_gradient(frame: FaceFrame, z: torch.Tensor, faces: torch.Tensor, n_verts: int) -> torch.Tensor:
    """(V, 3) gradient of ``sum_f <z_f, n_f(V)>`` in the vertices (thesis eq. 2.26).

    Args:
        frame: the :class:`FaceFrame` of the vertices; z: (F, 3); faces: (F, 3) long.
    """
    inv = _inverse_length(rowdot(frame.cross, frame.cross))[:, None]
    n = frame.cross * inv
    w = (z - rowdot(z, n)[:, None] * n) * inv
    a, b = _cross(w, frame.e1), _cross(w, frame.e2)
    # corner 0: w x (v2 - v1) = b - a; corner 1: w x (v0 - v2) = -b; corner 2: w x (v1 - v0) = a
    corners = torch.stack([b - a, -b, a], dim=1)
    out = z.new_zeros(n_verts, 3)
    return out.index_add_(0, faces.reshape(-1), corners.reshape(-1, 3))


@dataclass(frozen=True)
class SearchLine:
    """The faces along ``V - s G``: ``cross(s) = c0 + s c1 + s² c2``.

    Attributes:
        frame: the frame at ``s = 0``; g1, g2: (F, 3) edge vectors of ``-G``.
        c1, c2: (F, 3) the linear and quadratic terms of the cross product.
        zc: (F, 3) ``<z, c_k>`` for k = 0, 1, 2; quartic: (F, 5) coefficients of ``|cross(s)|²``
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
    def along(cls, frame: FaceFrame, grad: torch.Tensor, faces: torch.Tensor, z: torch.Tensor) -> SearchLine:
        """The line from ``frame`` along ``-grad`` (V, 3) for the normal term's weights ``z`` (F, 3)."""
        d = gather_rows(-grad, faces)
        g1, g2 = d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]
        c0 = frame.cross
        c1 = _cross(frame.e1, g2) + _cross(g1, frame.e2)
        c2 = _cross(g1, g2)
        zc = torch.stack([rowdot(z, c0), rowdot(z, c1), rowdot(z, c2)], dim=1)
        quartic = torch.stack([rowdot(c0, c0), 2 * rowdot(c0, c1), rowdot(c1, c1) + 2 * rowdot(c0, c2),
                               2 * rowdot(c1, c2), rowdot(c2, c2)], dim=1)
        return cls(frame, g1, g2, c1, c2, zc, quartic)

    def normal_term(self, s: torch.Tensor) -> torch.Tensor:
        """(F,) ``<z, n(s)>`` for a per-face step ``s`` (F,) or a scalar."""
        s = torch.as_tensor(s, dtype=self.zc.dtype, device=self.zc.device)
        q = self.quartic
        sq = q[:, 0] + s * (q[:, 1] + s * (q[:, 2] + s * (q[:, 3] + s * q[:, 4])))
        zc = self.zc
        return (zc[:, 0] + s * (zc[:, 1] + s * zc[:, 2])) * _inverse_length(sq)

    def frame_at(self, s: torch.Tensor) -> FaceFrame:
        """The :class:`FaceFrame` at a per-face step ``s`` (F,)."""
        s1 = s[:, None]
        f = self.frame
        return FaceFrame(f.e1 + s1 * self.g1, f.e2 + s1 * self.g2, f.cross + s1 * (self.c1 + s1 * self.c2))
