"""Graph and cotangent Laplacians (thesis (1.20)–(1.24)), block-diagonal over a batch.

Sign convention: every matrix returned here is ``D - W`` — positive semidefinite for symmetric
non-negative weights, ``(L f)_i = sum_j w_ij (f_i - f_j)``, rows summing to zero. The analyst's
Laplace–Beltrami operator is ``Delta_h = -M^{-1} C`` with ``C = cotmatrix(meshes)``.

Mapping to libigl: ``cotmatrix(meshes) == -igl.cotmatrix(V, F)`` (libigl returns the negative
semidefinite ``W - D`` with the same ``(cot a + cot b) / 2`` weights).
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..structures.meshes import Meshes, check_meshes
from ..structures.topology import prev_corner
from .assembly import symmetric_vertex_pattern, vertex_pattern
from .cotan import KINDS, cotan_pass
from .geometry import _safe_norm, edge_lengths, face_corners, per_mesh_mean
from .mass import vertex_areas

WEIGHTS = ("uniform", "scale_umbrella", "kernel", "cotan", "mean_value")
NORMALIZE = ("none", "row", "sym", "area")


def cotan_edge_weights(meshes: Meshes, clamp_negative: bool = False) -> torch.Tensor:
    """(E,) symmetric cotangent weights ``(cot alpha_ij + cot beta_ij) / 2``; boundary edges
    keep their single term. ``clamp_negative`` zeroes negative weights (obtuse pairs)."""
    check_meshes(meshes, "cotan_edge_weights")
    w = cotan_pass(meshes)[0]
    return w.clamp(min=0) if clamp_negative else w


def _stiffness(topo, w: torch.Tensor) -> torch.Tensor:
    """(V, V) ``D - W`` from symmetric edge weights ``w`` (E,)."""
    deg = w.new_zeros(topo.n_verts).index_add(0, topo.edges[:, 0], w).index_add(0, topo.edges[:, 1], w)
    return symmetric_vertex_pattern(topo).build(torch.cat([deg, -w]))


def mean_value_halfedge_weights(meshes: Meshes) -> torch.Tensor:
    """(2E,) Floater mean-value weights ``(tan(g/2) + tan(d/2)) / l_ij`` per half-edge slot
    (``2e``: ``edges[e,0] -> edges[e,1]``); ``g, d`` are the angles at the origin in the two
    faces of the edge. Not symmetric. Uses ``tan(t/2) = |a x b| / (|a||b| + a . b)``."""
    check_meshes(meshes, "mean_value_halfedge_weights")
    topo = meshes.topology
    a, b = face_corners(meshes.verts_packed(), topo.faces)
    la, lb = _safe_norm(a), _safe_norm(b)
    den = la * lb + (a * b).sum(-1)  # zero only for a straight (degenerate) corner: weight dropped
    ok = den > 0
    half_tan = torch.where(ok, _safe_norm(torch.linalg.cross(a, b, dim=-1)) / torch.where(ok, den, 1.0), 0.0)
    slot_ij = topo.halfedge_slot  # corner c -> c+1 is edge a
    slot_ik = prev_corner(topo.halfedge_slot) ^ 1  # reverse of (c+2 -> c) is edge b
    w = a.new_zeros(2 * topo.n_edges)
    # zero-length edges only occur on (allowed) degenerate faces: their weight is dropped
    w.index_add_(0, slot_ij.reshape(-1), (half_tan / torch.where(la > 0, la, 1.0)).reshape(-1))
    w.index_add_(0, slot_ik.reshape(-1), (half_tan / torch.where(lb > 0, lb, 1.0)).reshape(-1))
    return w


def halfedge_weights(meshes: Meshes, weights: str = "cotan", sigma: torch.Tensor | float | None = None,
                     clamp_negative: bool = False) -> torch.Tensor:
    """(2E,) raw weights ``w̄_ij`` per half-edge slot (see :mod:`torchsurf.structures.topology`).

    Args:
        weights: ``"uniform"`` (1), ``"scale_umbrella"`` (``1 / l_ij``), ``"kernel"``
            (``exp(-l_ij^2 / sigma^2)``), ``"cotan"``, ``"mean_value"``.
        sigma: heat-kernel width, scalar or (B,) per mesh; default the mesh's mean edge length.
    """
    check_meshes(meshes, "halfedge_weights")
    if weights not in WEIGHTS:
        raise InputError(f"weights must be one of {WEIGHTS}, got {weights!r}")
    if weights == "mean_value":
        return mean_value_halfedge_weights(meshes)
    return _symmetric_edge_weights(meshes, weights, sigma, clamp_negative).repeat_interleave(2)


def _symmetric_edge_weights(meshes: Meshes, weights: str, sigma, clamp_negative: bool) -> torch.Tensor:
    """(E,) one weight per edge for the symmetric weight kinds (all but ``"mean_value"``)."""
    topo = meshes.topology
    v = meshes.verts_packed()
    if weights == "cotan":
        return cotan_edge_weights(meshes, clamp_negative)
    if weights == "uniform":
        return v.new_ones(topo.n_edges)
    length = edge_lengths(v, topo.edges)
    if weights == "scale_umbrella":  # zero-length edges (allowed degenerate faces) get weight 0
        ok = length > 0
        return torch.where(ok, 1 / torch.where(ok, length, torch.ones_like(length)), 0.0)
    eb = meshes.edge_batch
    if sigma is None:
        sigma = per_mesh_mean(length, eb, len(meshes))
    sigma = torch.as_tensor(sigma, dtype=v.dtype, device=v.device).reshape(-1)
    if sigma.numel() not in (1, len(meshes)) or not bool((sigma > 0).all()):
        raise InputError(f"sigma must be positive, one value or one per mesh; got {sigma.tolist()}")
    s = sigma[eb] if sigma.numel() > 1 else sigma
    return torch.exp(-(length / s) ** 2)


def laplacian(meshes: Meshes, weights: str = "cotan", normalize: str = "none", *,
              sigma: torch.Tensor | float | None = None, mass: str = "voronoi",
              clamp_negative: bool = False) -> torch.Tensor:
    """(V, V) coalesced sparse COO Laplacian ``D - W`` in one of four normalisations.

    With raw half-edge weights ``w̄_ij`` (:func:`halfedge_weights`) and ``d_i = sum_j w̄_ij``:

    ========  ==========================  =============================================
    none      ``D̄ - W̄``                   stiffness; symmetric for symmetric weights
    row       ``I - D̄^{-1} W̄``            thesis (1.20)-(1.22); ``"uniform"`` = umbrella
    sym       ``I - D̄^{-1/2} W̄ D̄^{-1/2}``  symmetric spectral variant
    area      ``M^{-1} (D̄ - W̄)``           thesis (1.23) with ``"cotan"``; ``= -Delta_h``
    ========  ==========================  =============================================

    Rows sum to zero except for ``"sym"``, whose kernel is ``D̄^{1/2} 1``; vertices without
    edges get an all-zero row.
    Values are differentiable in the vertex positions; the sparsity pattern is cached on the
    topology, so repeated calls only recompute values.
    """
    check_meshes(meshes, "laplacian")
    if normalize not in NORMALIZE:
        raise InputError(f"normalize must be one of {NORMALIZE}, got {normalize!r}")
    if weights not in WEIGHTS:
        raise InputError(f"weights must be one of {WEIGHTS}, got {weights!r}")
    topo = meshes.topology
    if normalize == "none" and weights != "mean_value":  # symmetric: one value per edge
        return _stiffness(topo, _symmetric_edge_weights(meshes, weights, sigma, clamp_negative))
    w = halfedge_weights(meshes, weights, sigma, clamp_negative)
    origin = topo.edges.reshape(-1)
    target = topo.edges.flip(1).reshape(-1)
    deg = w.new_zeros(topo.n_verts).index_add(0, origin, w)
    if normalize == "none":
        diag, off = deg, w
    elif normalize == "area":
        area = vertex_areas(meshes, mass)
        area = torch.where(area > 0, area, torch.ones_like(area))  # isolated vertices: zero rows
        diag, off = deg / area, w / area[origin]
    else:
        has = deg != 0
        safe = torch.where(has, deg, torch.ones_like(deg))
        diag = has.to(w.dtype)
        off = w / safe[origin] if normalize == "row" else w / torch.sqrt(safe[origin] * safe[target])
    return vertex_pattern(topo).build(torch.cat([diag, -off]))


def cotmatrix(meshes: Meshes) -> torch.Tensor:
    """(V, V) cotangent stiffness matrix ``C`` (PSD, ``D - W``); ``C == -igl.cotmatrix``."""
    check_meshes(meshes, "cotmatrix")
    return laplacian(meshes, "cotan", "none")


def stiffness_and_mass(meshes: Meshes, mass: str = "voronoi") -> tuple[torch.Tensor, torch.Tensor]:
    """``(cotmatrix(meshes), vertex_areas(meshes, mass))`` from one pass over the faces.

    Returns:
        C: (V, V) sparse COO stiffness; areas: (V,) vertex areas (the diagonal of ``M``).
    """
    check_meshes(meshes, "stiffness_and_mass")
    if mass not in KINDS:
        raise InputError(f"mass kind must be one of {KINDS}, got {mass!r}")
    w, areas = cotan_pass(meshes, edge_weights=True, mass=mass)
    return _stiffness(meshes.topology, w), areas
