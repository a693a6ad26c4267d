"""Terms of the restoration energy (thesis eq. 2.4) and their proximal maps.

The normal-jump operator ``D`` (E_int, F) is applied matrix-free on the interior edges: for an
edge with faces ``a < b``, ``(D X)_e = l_e (X_a - X_b)``. Face and edge vectors are
coordinate-major, ``(3, F)`` and ``(3, E_int)`` (see :mod:`torchsurf.restoration.vstep`). All
functions are batched over a packed mesh batch; per-mesh parameters arrive already gathered to
edges or faces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from ..linalg.segments import Segments
from ..ops.geometry import edge_lengths, gather_rows, rowdot
from ..structures.meshes import Meshes
from .vstep import Gather, dot


@dataclass(frozen=True)
class JumpOperator:
    """Matrix-free ``D = diag(l) D̄`` over the interior edges of a packed batch.

    Attributes:
        face_a, face_b: (E_int,) long, the two faces of each interior edge (``a < b``).
        lengths: (E_int,) edge lengths ``l_e`` (constants of the V-step, whose ``J_V`` has no ``D``).
        n_faces: total faces F of the batch.
        gather_a, gather_b: the :class:`~torchsurf.restoration.vstep.Gather` of each side.
    """

    face_a: torch.Tensor
    face_b: torch.Tensor
    lengths: torch.Tensor
    n_faces: int
    gather_a: Gather
    gather_b: Gather

    def with_lengths(self, lengths: torch.Tensor) -> JumpOperator:
        """The same edges with other lengths (E_int,)."""
        return replace(self, lengths=lengths)

    def apply(self, X: torch.Tensor) -> torch.Tensor:
        """(3, E_int) ``D X`` for face data X (3, F)."""
        return self.lengths * (self.gather_a(X) - self.gather_b(X))

    def adjoint(self, Y: torch.Tensor) -> torch.Tensor:
        """(3, F) ``Dᵀ Y`` for edge data Y (3, E_int)."""
        w = self.lengths * Y
        out = Y.new_zeros(3, self.n_faces)
        return out.index_add_(1, self.face_a, w).index_add_(1, self.face_b, -w)

    def gram_diagonal(self) -> torch.Tensor:
        """(F,) diagonal of ``DᵀD``: the sum of ``l_e²`` over the interior edges of each face."""
        sq = self.lengths ** 2
        return sq.new_zeros(self.n_faces).index_add_(0, self.face_a, sq).index_add_(0, self.face_b, sq)


def interior_edges(meshes: Meshes) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Interior edges of the batch: ``(edge_ids, face_a, face_b)``, each (E_int,) long, ``a < b``.

    Boundary edges have a single face and a zero row of ``D``, so they are dropped.
    """
    ef = meshes.topology.edge_faces
    ids = torch.nonzero(ef[:, 1] >= 0).reshape(-1)
    pair = ef[ids]
    return ids, pair.min(1).values, pair.max(1).values


def jump_operator(verts: torch.Tensor, edges: torch.Tensor, face_a: torch.Tensor, face_b: torch.Tensor,
                  n_faces: int) -> JumpOperator:
    """``D`` with the edge lengths of ``verts`` (V, 3) for the interior ``edges`` (E_int, 2).

    The lengths keep ``verts``' autograd graph; pass ``verts.detach()`` to freeze them.
    """
    return JumpOperator(face_a, face_b, edge_lengths(verts, edges), n_faces, Gather(face_a), Gather(face_b))


def mc_penalty(t: torch.Tensor, a: torch.Tensor | float) -> torch.Tensor:
    """Minimax-concave penalty (thesis eq. 2.5), elementwise for ``t >= 0``:
    ``-a/2 t² + sqrt(2a) t`` below ``sqrt(2/a)``, then the plateau 1."""
    a = torch.as_tensor(a, dtype=t.dtype, device=t.device)
    return torch.where(t < torch.sqrt(2 / a), -0.5 * a * t * t + torch.sqrt(2 * a) * t, torch.ones_like(t))


def firm_threshold_scale(norm: torch.Tensor, alpha: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Multivariate firm thresholding as a factor: the minimiser over ``t`` of
    ``phi(|t|; a) + alpha/2 |t - r|²`` is ``scale * r`` for points ``r`` of norm ``norm``.

    Requires ``alpha > a`` (strong convexity, thesis condition 2.22). The scale is ``0`` for
    ``|r| <= sqrt(2a)/alpha``, ``1`` for ``|r| >= sqrt(2/a)``, and
    ``(alpha - sqrt(2a) / |r|) / (alpha - a)`` in between.

    Args:
        norm: (E,) ``|r|``; alpha, a: (E,) positive.
    Returns:
        (E,).
    """
    nu = alpha / (alpha - a)
    zeta = torch.sqrt(2 * a) / (alpha - a)
    scale = (nu - zeta / norm.clamp(min=torch.finfo(norm.dtype).tiny)).clamp(0, 1)
    return torch.where(norm > 0, scale, 0.0)


def sharp_edge_mask(normals: torch.Tensor, face_a: torch.Tensor, face_b: torch.Tensor,
                    threshold_deg: torch.Tensor | float) -> torch.Tensor:
    """(E_int,) bool ``M_E`` of thesis eq. 2.3: the angle between the unit normals (F, 3) of the
    two faces exceeds ``threshold_deg`` (degrees, scalar or (E_int,))."""
    cos = rowdot(gather_rows(normals, face_a), gather_rows(normals, face_b)).clamp(-1, 1)
    return torch.acos(cos) > torch.as_tensor(threshold_deg, dtype=cos.dtype, device=cos.device) * (math.pi / 180)


def restoration_energy(verts: torch.Tensor, target: torch.Tensor, normals: torch.Tensor, D: JumpOperator,
                       vertex_weight: torch.Tensor, edge_mask: torch.Tensor, a: torch.Tensor,
                       vertex_segments: Segments, edge_segments: Segments,
                       smooth_weight: torch.Tensor | float = 1.0) -> torch.Tensor:
    """Per-mesh energy ``J`` of thesis eq. 2.4 (B,):

    ``lam/2 sum_i M_V,i |v_i - v0_i|² + sum_e [M_E,e phi(|(DN)_e|; a) + (1 - M_E,e) w_e |(DN)_e|²]``
    (the thesis has ``w = 1``).

    Args:
        verts, target: (3, V); normals: (3, F) the face normals ``N(V)``; D: with the edge
        lengths of ``verts``; vertex_weight: (V,) ``lam M_V``; edge_mask: (E_int,) bool ``M_E``;
        a: (E_int,) per edge; vertex_segments, edge_segments: the meshes' rows;
        smooth_weight: ``w``, a number or (E_int,) per edge.
    """
    d = verts - target
    fidelity = vertex_segments.sum(0.5 * vertex_weight * dot(d, d))
    jump = D.apply(normals)
    sq = dot(jump, jump)
    reg = torch.where(edge_mask, mc_penalty(sq.clamp(min=0).sqrt(), a), smooth_weight * sq)
    return fidelity + edge_segments.sum(reg)
