"""The edge-flux operator of osmosis, one form for image grids, graphs and meshes (spec §3.3).

For an undirected graph with edges ``e = (p, q)``, a symmetric conductance ``c_e >= 0`` and an
antisymmetric dimensionless drift ``theta_e = theta_pq = -theta_qp``, the operator is

    (A u)_i = sum_{j in N(i)} c_ij [(1 - theta_ij) u_j - (1 + theta_ij) u_i],

i.e. the flux ``F_e = c_e [(1 - theta_e) u_q - (1 + theta_e) u_p]`` flows into ``p`` and out
of ``q``. Sign convention: ``A`` is the (negative semi-definite, for ``theta = 0``) generator,
``du/dt = A u``; with ``theta = 0`` and ``c = 1`` it is the graph Laplacian ``W - D``. Every
column sums to 0 (mass is conserved), the off-diagonals ``c (1 -/+ theta)`` are ``>= 0`` when
``|theta| <= 1``, and with the canonical ``theta = (v_q - v_p) / (v_q + v_p)`` on every edge
``A v = 0`` exactly.

The image grid (:func:`~torchsurf.osmosis.grid.grid_edges`, conductance ``g_half / h²``) and a
mesh graph (conductance ``2 w_ij``) are two ways of producing the edge list; the operator,
its matrix-free product, its diagonal and its COO assembly live here once.
"""

from __future__ import annotations

from functools import cached_property

import scipy.sparse
import torch
from torch import Tensor

from ..errors import InputError
from ..linalg.pattern import SparsityPattern


class EdgeFlux:
    """The operator ``A`` of the module docstring on a fixed graph, for batches of systems.

    Args:
        edges: ``(2, E)`` long, edge ``e`` joins ``edges[0, e] = p`` and ``edges[1, e] = q``
            (``p != q``; ``theta_e`` is the drift from ``p`` towards ``q``).
        n: number of nodes.

    Coefficients are ``c, theta`` of shape ``(..., E)``: one system per leading index. State
    vectors are ``(..., n)`` with the same leading dims.
    """

    def __init__(self, edges: Tensor, n: int):
        if not isinstance(edges, Tensor) or edges.dim() != 2 or edges.shape[0] != 2 \
                or edges.dtype not in (torch.int32, torch.int64):
            raise InputError(f"edges must be a (2, E) integer tensor, got "
                             f"{tuple(edges.shape) if isinstance(edges, Tensor) else type(edges).__name__}")
        edges = edges.long()
        if edges.numel() and (int(edges.min()) < 0 or int(edges.max()) >= n):
            raise InputError(f"edges index nodes outside [0, {n})")
        loops = (edges[0] == edges[1]).nonzero()[:, 0]
        if loops.numel():
            raise InputError(f"edges {loops[:10].tolist()} join a node to itself")
        self.edges, self.n = edges, int(n)
        p, q = edges
        # The stored entries: (p, q), (q, p) per edge and every diagonal (so I - tau A is stored),
        # kept as int32 CSR plus each raw entry's position (a few bytes per entry: megapixel grids).
        diagonal = torch.arange(self.n, device=edges.device) * (self.n + 1)
        keys, inverse = torch.unique(torch.cat([p * self.n + q, q * self.n + p, diagonal]), sorted=True,
                                     return_inverse=True)
        small = keys.numel() < 2 ** 31 and self.n < 2 ** 31
        index = torch.int32 if small else torch.int64
        self._position = inverse.to(index)
        self._crow = torch._convert_indices_from_coo_to_csr(keys // self.n, self.n, out_int32=small)
        self._col = (keys % self.n).to(index)
        self._blocks: dict[int, SparsityPattern] = {}

    @cached_property
    def _pattern(self) -> SparsityPattern:
        """The COO pattern of the stored entries (built for :meth:`matrix` only)."""
        rows = torch.repeat_interleave(torch.arange(self.n, device=self._col.device), self._crow.diff())
        return SparsityPattern(torch.stack([rows, self._col.long()]), (self.n, self.n))

    @cached_property
    def _slot(self) -> Tensor:
        """Positions of the raw entries of :meth:`_values`: (p, q), (p, p), (q, p), (q, q), (i, i)."""
        E, (p, q) = self.num_edges, self.edges
        pos = self._position.long()
        diagonal = pos[2 * E:]
        return torch.cat([pos[:E], diagonal[p], pos[E:2 * E], diagonal[q], diagonal])

    @property
    def num_edges(self) -> int:
        return self.edges.shape[1]

    def apply(self, u: Tensor, c: Tensor, theta: Tensor) -> Tensor:
        """Matrix-free ``A u``: ``u (..., n)``, ``c, theta (..., E)`` -> ``(..., n)``."""
        p, q = self.edges
        flux = c * ((1.0 - theta) * u[..., q] - (1.0 + theta) * u[..., p])
        out = torch.zeros_like(u).index_add_(-1, p, flux)
        return out.index_add_(-1, q, -flux)

    def diagonal(self, c: Tensor, theta: Tensor) -> Tensor:
        """The diagonal ``a_ii = -sum_j c_ij (1 + theta_ij)`` ``(..., n)`` (``<= 0``)."""
        p, q = self.edges
        shape = c.shape[:-1] + (self.n,)
        out = torch.zeros(shape, dtype=c.dtype, device=c.device).index_add_(-1, p, -c * (1.0 + theta))
        return out.index_add_(-1, q, -c * (1.0 - theta))

    def _values(self, c: Tensor, theta: Tensor) -> Tensor:
        """Coalesced values ``(..., nnz)`` of ``A`` (scatter of the four entries per edge)."""
        off_pq, off_qp = c * (1.0 - theta), c * (1.0 + theta)
        zeros = torch.zeros(c.shape[:-1] + (self.n,), dtype=c.dtype, device=c.device)
        raw = torch.cat([off_pq, -off_qp, off_qp, -off_pq, zeros], dim=-1)
        out = torch.zeros(c.shape[:-1] + (self._pattern.nnz,), dtype=c.dtype, device=c.device)
        return out.index_add_(-1, self._slot, raw)

    def matrix(self, c: Tensor, theta: Tensor) -> Tensor:
        """``A`` as a coalesced sparse COO: ``(n, n)`` for ``c, theta (E,)``, or the
        block-diagonal ``(K n, K n)`` of the ``K`` systems of ``c, theta (K, E)`` (system ``k``
        on rows ``k n ... (k + 1) n - 1``). Every diagonal entry is stored."""
        if c.shape != theta.shape or c.shape[-1] != self.num_edges or c.dim() not in (1, 2):
            raise InputError(f"c and theta must both be (E,) or (K, E) with E = {self.num_edges}, "
                             f"got {tuple(c.shape)} and {tuple(theta.shape)}")
        values = self._values(c, theta)
        if c.dim() == 1:
            return self._pattern.coo(values)
        K = c.shape[0]
        if K not in self._blocks:
            offsets = torch.arange(K, device=values.device) * self.n
            idx = (self._pattern.indices[:, None, :] + offsets[None, :, None]).reshape(2, -1)
            self._blocks = {K: SparsityPattern(idx, (K * self.n, K * self.n))}
        return self._blocks[K].coo(values.reshape(-1))

    def implicit_system(self, c: Tensor, theta: Tensor, tau: float) -> scipy.sparse.csr_matrix:
        """``I - tau A`` of one system, ``c, theta (E,)``, as a scipy CSR on the host, without the
        COO tensor and its conversions (the values of ``add_diagonal(matrix(c, theta), 1,
        scale=-tau)``, bit for bit: the same sums in the same order)."""
        E = self.num_edges
        values = torch.zeros(self._col.numel(), dtype=c.dtype, device=c.device)
        values.index_add_(0, self._position[:2 * E], torch.cat([c * (1.0 - theta), c * (1.0 + theta)]))
        diagonal = self._position[2 * E:]
        values[diagonal] = self.diagonal(c, theta)
        values.mul_(-tau)
        values[diagonal] += 1.0
        return scipy.sparse.csr_matrix((values.cpu().numpy(), self._col.cpu().numpy(), self._crow.cpu().numpy()),
                                       shape=(self.n, self.n))
