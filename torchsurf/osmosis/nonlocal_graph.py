"""Non-local osmosis on point sets and meshes: the graph of the rescaled kernel (thesis §5.3-5.5,
spec ch. 5-6 §2).

The kernel is a truncated Gaussian ``W(z) = kappa exp(-|z|²)`` on ``|z| < R`` in ``d``
dimensions, with ``kappa`` fixed by the moment condition (5.12) on ``W²``,
``int W(z)² z_i z_j dz = delta_ij``; the rescaled kernel (Def. 5.4.1) is
``W_eps(z) = W(z / eps) / eps^(d/2 + 1)`` (support ``eps R``). The graph weight of a pair is
the quadrature of ``W_eps²``, ``w_ij = c_ij W_eps(x_i - x_j)²`` with cell measures ``c_ij``
(``h^d`` on a grid, ``sqrt(a_i a_j)`` of the vertex areas on a mesh), so that the graph
Laplacian ``2 sum_j w_ij (u_j - u_i)`` approximates ``2 int W_eps²(x - y)(u(y) - u(x)) dy``,
which tends to ``Δu`` as ``eps -> 0`` (the second moment is exactly 1). With the canonical
drift of :func:`~torchsurf.osmosis.graph_theta` the graph operator is the discrete non-local
osmosis operator, whose local limit ``Δu - div(u ∇ log v)`` is Conjecture 5.4.1
(``scripts/osmosis_nonlocal_limit.py`` measures the order of the operator's convergence).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.spatial
import scipy.special
import torch
from torch import Tensor

from ..errors import InputError
from ..ops.mass import vertex_areas
from ..structures.graphs import Graphs
from ..structures.meshes import Meshes, check_meshes


def kernel_constant(dim: int, support: float = 3.0) -> float:
    """``kappa`` of ``W(z) = kappa exp(-|z|²)``, ``|z| < support``, such that
    ``int W² z_1² dz = 1`` in ``dim`` dimensions (closed form with the regularised incomplete
    gamma function: ``int_{|z|<R} e^{-2|z|²} z_1² dz = S_{d-1} Γ(d/2+1) P(d/2+1, 2R²) / (d 2^{d/2+2})``)."""
    if not (isinstance(dim, int) and dim >= 1) or not support > 0:
        raise InputError(f"kernel_constant needs dim >= 1 and support > 0, got {dim}, {support}")
    sphere = 2 * math.pi ** (dim / 2) / math.gamma(dim / 2)
    a = dim / 2 + 1
    moment = sphere * math.gamma(a) * scipy.special.gammainc(a, 2 * support ** 2) / (dim * 2 ** (dim / 2 + 2))
    return 1.0 / math.sqrt(moment)


def nonlocal_weights(dist: Tensor, eps, dim: int, support: float = 3.0) -> Tensor:
    """``W_eps(dist)²`` of pair distances ``dist (M,)`` (0 beyond ``eps * support``); ``eps`` a
    scalar or ``(M,)`` per pair."""
    eps = torch.as_tensor(eps, dtype=dist.dtype, device=dist.device)
    if not bool((eps > 0).all()):
        raise InputError(f"kernel scale eps must be > 0, got {eps.tolist()}")
    kappa = kernel_constant(dim, support)
    z = dist / eps
    w = (kappa ** 2) * torch.exp(-2 * z ** 2) / eps ** (dim + 2)
    return torch.where(z < support, w, torch.zeros_like(w))


def nonlocal_graph(points: Tensor, eps, cell, dim: int | None = None, support: float = 3.0,
                   vertex_ptr: Tensor | None = None) -> Graphs:
    """Graph of all pairs closer than ``eps * support`` with weights ``cell_ij W_eps(x_i - x_j)²``.

    Args:
        points: ``(N, D)`` float64 positions (packed over the graphs of ``vertex_ptr``).
        eps: kernel scale, one value or ``(B,)`` per graph; support: ``R`` in units of ``eps``.
        cell: quadrature measure, a scalar (``h^d`` of a grid) or ``(N,)`` per point (the pair
            gets ``sqrt(c_i c_j)``).
        dim: the data's intrinsic dimension ``d`` (default ``D``; 2 for a surface in 3-D).
        vertex_ptr: ``(B + 1,)`` offsets of a batch (pairs never join two graphs); default one graph.

    Raises:
        InputError: bad shapes or scales; a point with no neighbour within the support.
    """
    x = torch.as_tensor(points)
    if x.dim() != 2 or not x.is_floating_point() or x.shape[0] < 2:
        raise InputError(f"points must be an (N, D) float tensor with N >= 2, got {tuple(x.shape)}")
    n = x.shape[0]
    dim = x.shape[1] if dim is None else int(dim)
    ptr = torch.tensor([0, n]) if vertex_ptr is None else torch.as_tensor(vertex_ptr).cpu()
    scale = torch.as_tensor(eps, dtype=torch.float64).reshape(-1).expand(ptr.numel() - 1)
    if not bool((scale > 0).all()) or not support > 0:
        raise InputError(f"eps and support must be > 0, got {scale.tolist()}, {support}")
    c = torch.as_tensor(cell, dtype=x.dtype)
    if c.dim() not in (0, 1) or (c.dim() == 1 and c.shape != (n,)) or not bool((c > 0).all()):
        raise InputError(f"cell must be a positive scalar or ({n},) measures")
    xs = x.detach().cpu().numpy()
    pairs = []
    for lo, hi, r in zip(ptr[:-1].tolist(), ptr[1:].tolist(), (scale * support).tolist()):
        tree = scipy.spatial.cKDTree(xs[lo:hi])  # set-up only: one k-d tree per graph
        pairs.append(tree.query_pairs(r, output_type="ndarray") + lo)
    e = torch.sort(torch.from_numpy(np.concatenate(pairs)).long(), dim=1).values
    dist = (x.detach().cpu()[e[:, 0]] - x.detach().cpu()[e[:, 1]]).norm(dim=1)
    measure = c if c.dim() == 0 else (c[e[:, 0]] * c[e[:, 1]]).sqrt()
    owner = torch.repeat_interleave(torch.arange(ptr.numel() - 1), ptr.diff())
    w = measure * nonlocal_weights(dist, scale.to(x.dtype)[owner[e[:, 0]]], dim, support)
    keep = w > 0
    e, w = e[keep], w[keep]
    deg = torch.zeros(n, dtype=torch.long).index_add_(0, e.reshape(-1), torch.ones(2 * e.shape[0], dtype=torch.long))
    if bool((deg == 0).any()):
        lonely = (deg == 0).nonzero()[:5, 0].tolist()
        raise InputError(f"nonlocal_graph: points {lonely} have no neighbour within eps * support = "
                         f"{float((scale * support)[owner[lonely]].max()):.4g}; raise eps")
    return Graphs(e.to(x.device), w.to(x.device), ptr.to(x.device))


def mesh_nonlocal_graph(meshes: Meshes, eps, support: float = 3.0, areas: str = "voronoi") -> Graphs:
    """:func:`nonlocal_graph` of a mesh batch's vertices: Euclidean distances (the geodesic ones
    to second order inside the support), ``d = 2`` and the vertex areas ``areas`` as cells;
    ``eps`` one value or ``(B,)`` per mesh."""
    check_meshes(meshes, "mesh_nonlocal_graph")
    return nonlocal_graph(meshes.verts_packed().detach(), eps, vertex_areas(meshes, areas).detach(), 2, support,
                          meshes.vertex_ptr)

