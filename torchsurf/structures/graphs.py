"""Weighted undirected graphs (graph p-Laplacian, ch. 4; graph osmosis, ch. 5 and 7), batched as a
disjoint union.

A :class:`Graphs` batch stores every undirected edge once, ``edges[e] = (i_e, j_e)`` with
``i_e < j_e`` in packed vertex ids, and one weight ``w_e > 0`` per edge, so the thesis's
``1/2 sum over ordered pairs`` is ``sum_e``. Builders: :func:`grid_graph` (the square grid of
the thesis's tables, images), :func:`knn_graph` (point sets), :func:`edge_list_graph`; mesh
edge graphs are :func:`torchsurf.ops.mesh_graph`. Vertex sets on an edge list: :func:`component_labels`,
:func:`hop_distance`, :func:`dilate`, :func:`cut_vertices`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..errors import InputError

DIAGONALS = (None, "parallel")


@dataclass(frozen=True)
class Graphs:
    """A batch of B weighted undirected graphs (disjoint union, packed vertex ids).

    Attributes:
        edges: ``(M, 2)`` long, each undirected edge once, ``edges[:, 0] < edges[:, 1]``,
            both ends in the same graph.
        weights: ``(M,)`` float, ``w_e > 0``.
        vertex_ptr: ``(B + 1,)`` long, graph ``b`` owns vertices ``vertex_ptr[b]:vertex_ptr[b+1]``.
    """

    edges: Tensor
    weights: Tensor
    vertex_ptr: Tensor

    def __post_init__(self):
        e, w, ptr = self.edges, self.weights, self.vertex_ptr
        if e.dim() != 2 or e.shape[1] != 2 or e.dtype != torch.long:
            raise InputError(f"Graphs.edges must be (M, 2) long, got {tuple(e.shape)} {e.dtype}")
        if w.shape != (e.shape[0],) or not w.is_floating_point():
            raise InputError(f"Graphs.weights must be ({e.shape[0]},) float, got {tuple(w.shape)} {w.dtype}")
        if ptr.dim() != 1 or ptr.numel() < 2 or bool((ptr[1:] < ptr[:-1]).any()) or int(ptr[0]) != 0:
            raise InputError("Graphs.vertex_ptr must be a non-decreasing (B+1,) offset vector from 0")
        if not bool(torch.isfinite(w).all()) or not bool((w > 0).all()):
            bad = torch.nonzero(~(w > 0) | ~torch.isfinite(w)).flatten()[:10].tolist()
            raise InputError(f"graph weights must be finite and > 0; bad edges {bad}")
        if e.numel():
            n = int(ptr[-1])
            if int(e.min()) < 0 or int(e.max()) >= n or bool((e[:, 0] >= e[:, 1]).any()):
                raise InputError(f"Graphs.edges must satisfy 0 <= i < j < {n}")
            owner = self.vertex_batch
            if bool((owner[e[:, 0]] != owner[e[:, 1]]).any()):
                raise InputError("Graphs.edges joins vertices of different graphs")

    def __len__(self) -> int:
        return self.vertex_ptr.numel() - 1

    @property
    def n_verts(self) -> int:
        return int(self.vertex_ptr[-1])

    @property
    def num_verts_per_graph(self) -> Tensor:
        """``(B,)`` long vertex counts."""
        return self.vertex_ptr.diff()

    @property
    def vertex_batch(self) -> Tensor:
        """``(N,)`` long: graph of each packed vertex."""
        return torch.repeat_interleave(torch.arange(len(self), device=self.edges.device),
                                       self.num_verts_per_graph.to(self.edges.device))

    @property
    def edge_batch(self) -> Tensor:
        """``(M,)`` long: graph of each edge."""
        return self.vertex_batch[self.edges[:, 0]]

    @property
    def dtype(self) -> torch.dtype:
        return self.weights.dtype

    @property
    def device(self) -> torch.device:
        return self.weights.device

    def valence(self) -> Tensor:
        """``(N,)`` long number of edges at each vertex."""
        ones = torch.ones(self.edges.shape[0], dtype=torch.long, device=self.device)
        return torch.zeros(self.n_verts, dtype=torch.long, device=self.device) \
            .index_add_(0, self.edges[:, 0], ones).index_add_(0, self.edges[:, 1], ones)

    def adjacency(self) -> Tensor:
        """``(N, N)`` coalesced sparse COO symmetric weight matrix ``W`` (block diagonal)."""
        idx = torch.cat([self.edges.T, self.edges.flip(1).T], 1)
        return torch.sparse_coo_tensor(idx, torch.cat([self.weights, self.weights]),
                                       (self.n_verts, self.n_verts), check_invariants=False).coalesce()

    def laplacian(self) -> Tensor:
        """``(N, N)`` coalesced sparse COO combinatorial Laplacian ``D - W`` (the ``p = 2`` operator)."""
        W = self.adjacency()
        deg = torch.sparse.sum(W, 1).to_dense()
        diag = torch.arange(self.n_verts, device=self.device).expand(2, -1)
        return (torch.sparse_coo_tensor(diag, deg, W.shape, check_invariants=False) - W).coalesce()

    def components(self) -> Tensor:
        """``(B,)`` long number of connected components of each graph (setup-time, on the CPU)."""
        labels = torch.as_tensor(component_labels(self.edges, self.n_verts))
        owner = self.vertex_batch.cpu()
        return torch.tensor([labels[owner == b].unique().numel() for b in range(len(self))])

    def repeat(self, times: int) -> Graphs:
        """The batch repeated ``times`` times (e.g. one copy per value of ``p``)."""
        return cat_graphs([self] * times)

    def __getitem__(self, b: int) -> Graphs:
        """Graph ``b`` alone (vertex ids from 0)."""
        lo, hi = int(self.vertex_ptr[b]), int(self.vertex_ptr[b + 1])
        keep = self.edge_batch == b
        return Graphs(self.edges[keep] - lo, self.weights[keep], self.vertex_ptr.new_tensor([0, hi - lo]))

    def to(self, device=None, dtype: torch.dtype | None = None) -> Graphs:
        """The batch on ``device`` with weights of ``dtype``."""
        return Graphs(self.edges.to(device), self.weights.to(device=device, dtype=dtype), self.vertex_ptr.to(device))


def cat_graphs(graphs: Sequence[Graphs]) -> Graphs:
    """Disjoint union of graph batches, in order."""
    if not graphs:
        raise InputError("cat_graphs needs at least one batch")
    offsets = torch.tensor([0] + [g.n_verts for g in graphs]).cumsum(0)
    edges = torch.cat([g.edges + int(o) for g, o in zip(graphs, offsets)])
    ptr = torch.cat([graphs[0].vertex_ptr.new_zeros(1)] + [g.vertex_ptr[1:] + int(o) for g, o in zip(graphs, offsets)])
    return Graphs(edges, torch.cat([g.weights for g in graphs]), ptr)


def edge_list_graph(edges, weights=None, n_verts: int | None = None, dtype=torch.float64) -> Graphs:
    """One graph from an ``(M, 2)`` edge list (any order, duplicates and self loops dropped,
    duplicate weights must agree: the first is kept) and optional ``(M,)`` weights (default 1)."""
    e = torch.as_tensor(edges, dtype=torch.long)
    if e.dim() != 2 or e.shape[1] != 2:
        raise InputError(f"edges must be (M, 2), got {tuple(e.shape)}")
    w = torch.ones(e.shape[0], dtype=dtype, device=e.device) if weights is None else \
        torch.as_tensor(weights, dtype=dtype, device=e.device)
    n = int(e.max()) + 1 if n_verts is None else int(n_verts)
    keep = e[:, 0] != e[:, 1]
    e, w = torch.sort(e[keep], dim=1).values, w[keep]
    key, first = torch.unique(e[:, 0] * n + e[:, 1], return_inverse=True)
    pick = torch.full((key.numel(),), e.shape[0], dtype=torch.long, device=e.device).scatter_reduce(
        0, first, torch.arange(e.shape[0], device=e.device), "amin")
    return Graphs(e[pick], w[pick], torch.tensor([0, n], device=e.device))


def grid_graph(ny: int, nx: int | None = None, diagonal: str | None = None, image: Tensor | None = None,
               sigma: float = 0.1, dtype=torch.float64) -> Graphs:
    """The graph of an ``ny x nx`` vertex grid (pixel ``(y, x)`` is vertex ``y * nx + x``).

    Args:
        diagonal: ``None`` (4-neighbour grid) or ``"parallel"``: every cell also gets its
            ``(y, x) - (y+1, x+1)`` diagonal, the triangulated square of the thesis's Tables
            4.1 and Fig 4.5 (15 x 15: 225 vertices, 616 edges, spec §6.1).
        image: optional ``(ny, nx)`` intensities; weights ``exp(-(I_i - I_j)² / sigma²)``
            instead of 1.

    Returns:
        :class:`Graphs` with one graph.
    """
    nx = ny if nx is None else nx
    if ny < 1 or nx < 1 or ny * nx < 2:
        raise InputError(f"grid_graph needs at least two vertices, got {ny} x {nx}")
    if diagonal not in DIAGONALS:
        raise InputError(f"diagonal must be one of {DIAGONALS}, got {diagonal!r}")
    idx = torch.arange(ny * nx).reshape(ny, nx)
    pairs = [(idx[:, :-1], idx[:, 1:]), (idx[:-1, :], idx[1:, :])]
    if diagonal == "parallel":
        pairs.append((idx[:-1, :-1], idx[1:, 1:]))
    edges = torch.cat([torch.stack([a.reshape(-1), b.reshape(-1)], 1) for a, b in pairs])
    if image is None:
        w = torch.ones(edges.shape[0], dtype=dtype)
    else:
        img = torch.as_tensor(image, dtype=dtype)
        if img.shape != (ny, nx):
            raise InputError(f"image must be ({ny}, {nx}), got {tuple(img.shape)}")
        flat = img.reshape(-1)
        w = torch.exp(-((flat[edges[:, 0]] - flat[edges[:, 1]]) / sigma) ** 2)
    return Graphs(edges, w, torch.tensor([0, ny * nx]))


def knn_graph(points: Tensor, k: int = 8, sigma: float | None = None) -> Graphs:
    """Symmetrised k-nearest-neighbour graph of a point set ``(N, d)``, Gaussian weights
    ``exp(-|x_i - x_j|² / sigma²)`` (``sigma`` default: the mean neighbour distance)."""
    x = torch.as_tensor(points)
    if x.dim() != 2 or x.shape[0] <= k or k < 1:
        raise InputError(f"knn_graph needs (N, d) points with N > k >= 1, got {tuple(x.shape)} and k={k}")
    d = torch.cdist(x, x)
    d.fill_diagonal_(float("inf"))
    dist, nbr = d.topk(k, dim=1, largest=False)
    s = float(dist.mean()) if sigma is None else sigma
    rows = torch.arange(x.shape[0], device=x.device).repeat_interleave(k)
    edges = torch.stack([rows, nbr.reshape(-1)], 1)
    return edge_list_graph(edges, torch.exp(-(dist.reshape(-1) / s) ** 2), x.shape[0], x.dtype)


def _adjacency(edges: Tensor, n: int):
    """scipy CSR pattern ``(n, n)`` of ``edges (M, 2)`` (one direction; graph routines symmetrise)."""
    from scipy.sparse import coo_matrix

    e = edges.cpu().numpy()
    return coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()


def component_labels(edges: Tensor, n: int) -> np.ndarray:
    """``(n,)`` connected-component label of every node of ``edges (M, 2)`` (numpy, setup-time)."""
    from scipy.sparse.csgraph import connected_components

    return connected_components(_adjacency(edges, n), directed=False)[1]


def hop_distance(edges: Tensor, n: int, seeds: Tensor) -> Tensor:
    """``(n,)`` long BFS hops along ``edges (M, 2)`` from the nearest node of ``seeds (n,)`` bool;
    ``-1`` where no seed is reachable (another component, or no seed)."""
    from scipy.sparse.csgraph import dijkstra

    src = torch.nonzero(seeds.cpu()).reshape(-1).numpy()
    if src.size == 0:
        return torch.full((n,), -1, dtype=torch.long, device=seeds.device)
    d = dijkstra(_adjacency(edges, n), directed=False, indices=src, unweighted=True, min_only=True)
    return torch.as_tensor(np.where(np.isfinite(d), d, -1).astype(np.int64), device=seeds.device)


def dilate(edges: Tensor, mask: Tensor, rings: int) -> Tensor:
    """``(n,)`` bool: ``mask (n,)`` bool grown by ``rings >= 0`` edge rings along ``edges (M, 2)``."""
    out = mask.clone()
    for _ in range(rings):
        hit = out[edges].any(1)
        out = out.index_fill(0, edges[hit].reshape(-1), True)
    return out


def cut_vertices(edges: Tensor, mask: Tensor) -> Tensor:
    """``(n,)`` bool: both ends of every edge of ``edges (M, 2)`` that joins ``mask (n,)`` bool to
    its complement (``& mask``: the mask's inner rim; ``& ~mask``: its outer ring)."""
    cut = mask[edges[:, 0]] != mask[edges[:, 1]]
    out = torch.zeros_like(mask)
    out[edges[cut].reshape(-1)] = True
    return out
