"""p-spectral segmentation of meshes (thesis §4.4.3, spec §6.6).

The thesis shows that for small ``p`` the p-eigenfunctions become nearly piecewise constant on
the parts of a shape, but gives no clustering step. Ours (an extension, as the spec suggests):
k-means with k-means++ seeding on the rows of the embedding ``[f^(2), ..., f^(K)]``, each
column standardised (unit standard deviation), the best of several restarts by inertia.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ..errors import InputError
from ..ops.graphs import mesh_graph
from ..structures.meshes import Meshes, check_meshes
from .eigen import EigenResult, p_eigenpairs
from .params import SpectralParams, load_params


def kmeans(X: Tensor, k: int, restarts: int = 10, iters: int = 100, seed: int = 0) -> tuple[Tensor, Tensor]:
    """Lloyd's k-means with k-means++ seeding; returns ``(labels (n,) long, inertia ())``, the best
    of ``restarts`` runs.

    Args:
        X: ``(n, d)`` points, ``n >= k``.
    """
    if X.dim() != 2 or X.shape[0] < k or k < 1:
        raise InputError(f"kmeans needs (n, d) points with n >= k >= 1, got {tuple(X.shape)} and k={k}")
    gen = torch.Generator().manual_seed(seed)
    best_labels, best = None, None
    for _ in range(restarts):
        centres = X[torch.randint(X.shape[0], (1,), generator=gen)]
        for _ in range(1, k):  # k-means++: next centre drawn with probability ~ squared distance
            d2 = torch.cdist(X, centres).amin(1) ** 2
            prob = (d2 / d2.sum()).cpu() if float(d2.sum()) > 0 else torch.full((X.shape[0],), 1.0 / X.shape[0])
            centres = torch.cat([centres, X[torch.multinomial(prob, 1, generator=gen).to(X.device)]])
        labels = torch.cdist(X, centres).argmin(1)
        for _ in range(iters):
            counts = torch.bincount(labels, minlength=k).to(X)
            sums = torch.zeros(k, X.shape[1], dtype=X.dtype, device=X.device).index_add_(0, labels, X)
            centres = torch.where(counts[:, None] > 0, sums / counts.clamp_min(1)[:, None], centres)
            new = torch.cdist(X, centres).argmin(1)
            if bool((new == labels).all()):
                break
            labels = new
        inertia = ((X - centres[labels]) ** 2).sum()
        if best is None or inertia < best:
            best, best_labels = inertia, labels
    return best_labels, best


@dataclass
class Segmentation:
    """Labels of a segmented mesh batch.

    Attributes:
        labels: ``(V,)`` long packed per-vertex segment ids in ``[0, k)`` per mesh.
        eigen: the :class:`~torchsurf.spectral.EigenResult` of the embedding.
        params: the settings used.
    """

    labels: Tensor
    eigen: EigenResult
    params: SpectralParams


def segment(meshes: Meshes, params: SpectralParams | dict | str | None = None, progress: bool = False,
            **overrides) -> Segmentation:
    """Segment every mesh of a batch into ``params.k`` parts from its p-eigenfunctions.

    Args:
        meshes: B meshes, each connected.
        params: :class:`SpectralParams` (``p``, ``k``, ``n_eigs``, ``weights``, solver settings),
            a preset name (``"segment"``), a mapping or a YAML file; ``overrides`` replace fields.
    """
    prm = load_params("segment" if params is None else params, overrides)
    check_meshes(meshes, "segment")
    graphs = mesh_graph(meshes, prm.weights)
    eig = p_eigenpairs(graphs, prm.p, prm.embedding_size, prm, progress=progress)
    labels = torch.empty(graphs.n_verts, dtype=torch.long, device=graphs.device)
    ptr = graphs.vertex_ptr.tolist()
    for b in range(len(graphs)):
        emb = eig.f[ptr[b]:ptr[b + 1], 1:]
        labels[ptr[b]:ptr[b + 1]] = kmeans(emb / emb.std(0, keepdim=True).clamp_min(1e-300), prm.k,
                                           prm.kmeans_restarts, prm.kmeans_iter, prm.seed)[0]
    return Segmentation(labels, eig, prm)
