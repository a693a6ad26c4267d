"""The graph p-Laplacian, its energy, the p-Rayleigh quotient and their gradients (spec §1.3-§1.6,
§2.3, §3.1), batched over the graphs of a :class:`~torchsurf.spectral.Graphs` union.

Conventions (the ones that reproduce the thesis's tables, spec §1.6, §8.4):

* ``psi_p(x) = |x|^(p-2) x``, with inverse ``psi_q``, ``q = p / (p - 1)``;
* ``p_laplacian(f) = -Delta_p f``, ``(-Delta_p f)_i = sum_j w_ij^(p/2) psi_p(f_i - f_j)``: the
  positive operator, ``= (D - W) f`` at ``p = 2`` like :func:`torchsurf.ops.laplacian`;
* ``E_p(f) = sum_e w_e^(p/2) |f_i - f_j|^p`` (undirected edges, no ``1/p``),
  ``R_p(f) = E_p(f) / ||f||_p^p``.

``p`` is a float or a ``(B,)`` tensor, one exponent per graph, so one union holds several
graphs or several ``p`` on copies of one graph. Vertex functions are packed ``(N,)`` tensors.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError
from ..loop import item_sum
from ..structures.graphs import Graphs

Exponent = float | Tensor


def psi(x: Tensor, p: Exponent) -> Tensor:
    """Duality map ``psi_p(x) = sign(x) |x|^(p-1)`` elementwise (``p`` broadcast against ``x``).

    At ``x = 0`` it is 0 (its autograd derivative there is that of ``|x|^(p-1)``: infinite for
    ``p < 2``, so differentiate it only away from zeros).
    """
    return torch.sign(x) * x.abs() ** (p - 1)


def conjugate(p: Exponent) -> Exponent:
    """Hölder conjugate ``q = p / (p - 1)``."""
    return p / (p - 1)


def psi_inv(y: Tensor, p: Exponent) -> Tensor:
    """Inverse duality map ``psi_p^{-1}(y) = psi_q(y) = sign(y) |y|^(1/(p-1))``."""
    return psi(y, conjugate(p))


def check_exponent(graphs: Graphs, p: Exponent, lo: float = 1.0) -> Tensor:
    """``(B,)`` exponents of the graphs of ``graphs`` (a float is shared), each ``> lo``."""
    pt = torch.as_tensor(p, dtype=graphs.dtype, device=graphs.device).reshape(-1)
    if pt.numel() == 1:
        pt = pt.expand(len(graphs))
    if pt.numel() != len(graphs):
        raise InputError(f"p must be one value or one per graph ({len(graphs)}), got {pt.numel()}")
    if not bool((pt > lo).all()) or not bool(torch.isfinite(pt).all()):
        raise InputError(f"p must be finite and > {lo}, got {pt.tolist()}")
    return pt


def _per_edge(graphs: Graphs, p: Exponent) -> tuple[Tensor, Tensor]:
    """``(p_e, w_e^(p_e/2))`` per edge, ``(M,)`` each."""
    pe = check_exponent(graphs, p)[graphs.edge_batch]
    return pe, graphs.weights ** (pe / 2)


def _check_function(graphs: Graphs, f: Tensor, name: str = "f") -> None:
    if f.shape != (graphs.n_verts,):
        raise InputError(f"{name} must be a packed vertex function ({graphs.n_verts},), got {tuple(f.shape)}")


def edge_differences(graphs: Graphs, f: Tensor) -> Tensor:
    """``(M,)`` ``d_e = f_{i_e} - f_{j_e}``; the graph gradient (4.8) is ``-sqrt(w_e) d_e``."""
    return f[graphs.edges[:, 0]] - f[graphs.edges[:, 1]]


def p_laplacian(graphs: Graphs, f: Tensor, p: Exponent) -> Tensor:
    """``(N,)`` ``-Delta_p f``: ``(-Delta_p f)_i = sum_{j ~ i} w_ij^(p/2) psi_p(f_i - f_j)`` (4.11).

    Positive convention: ``<f, -Delta_p f> = E_p(f) >= 0`` and ``-Delta_2 f = (D - W) f``.
    """
    _check_function(graphs, f)
    pe, wp = _per_edge(graphs, p)
    a = wp * psi(edge_differences(graphs, f), pe)
    return torch.zeros_like(f).index_add(0, graphs.edges[:, 0], a).index_add(0, graphs.edges[:, 1], -a)


def p_energy(graphs: Graphs, f: Tensor, p: Exponent) -> Tensor:
    """``(B,)`` ``E_p(f) = sum_e w_e^(p/2) |f_i - f_j|^p`` (undirected edges, no ``1/p``);
    its gradient is ``p (-Delta_p f)``."""
    _check_function(graphs, f)
    pe, wp = _per_edge(graphs, p)
    return item_sum(wp * edge_differences(graphs, f).abs() ** pe, graphs.edge_batch, len(graphs))


def p_norm_p(graphs: Graphs, f: Tensor, p: Exponent) -> Tensor:
    """``(B,)`` ``||f||_p^p = sum_i |f_i|^p`` per graph; its gradient is ``p psi_p(f)``."""
    _check_function(graphs, f)
    pv = check_exponent(graphs, p)[graphs.vertex_batch]
    return item_sum(f.abs() ** pv, graphs.vertex_batch, len(graphs))


def p_rayleigh_quotient(graphs: Graphs, f: Tensor, p: Exponent) -> Tensor:
    """``(B,)`` ``R_p(f) = E_p(f) / ||f||_p^p`` (4.16), scale invariant; ``= f^T L f / f^T f`` at p=2."""
    return p_energy(graphs, f, p) / p_norm_p(graphs, f, p)


def p_rayleigh_gradient(graphs: Graphs, f: Tensor, p: Exponent) -> Tensor:
    """``(N,)`` closed-form ``grad R_p(f) = p / ||f||_p^p (-Delta_p f - R_p(f) psi_p(f))`` (4.22);
    it vanishes exactly at the eigenvectors, with ``lambda = R_p(f)``."""
    pt = check_exponent(graphs, p)
    vb = graphs.vertex_batch
    norm = p_norm_p(graphs, f, pt)
    R = p_energy(graphs, f, pt) / norm
    return (pt / norm)[vb] * (p_laplacian(graphs, f, pt) - R[vb] * psi(f, pt[vb]))


def transformed_rayleigh_quotient(graphs: Graphs, u: Tensor, p: Exponent) -> Tensor:
    """``(B,)`` ``R~_p(u) = R_p(psi_p^{-1}(u))`` (4.41) in the variable ``u = psi_p(f)``, where the
    p-orthogonality constraints are linear (spec §2.3)."""
    pv = check_exponent(graphs, p)[graphs.vertex_batch]
    return p_rayleigh_quotient(graphs, psi_inv(u, pv), p)


def transformed_rayleigh_gradient(graphs: Graphs, u: Tensor, p: Exponent, eps: float = 0.0) -> Tensor:
    """``(N,)`` closed-form ``grad_u R~_p = q / ||u||_q^q |u|^(r-1) (-Delta_p f - R~ u)`` with
    ``f = psi_p^{-1}(u)``, ``r = 1/(p-1)`` (spec §3.1; continuous for ``p <= 2``).

    ``eps > 0`` evaluates the factor ``|u|^(r-1)`` at ``max(|u|, eps)``: for ``p > 2`` (``r < 1``)
    it is singular at 0 (an experimental extension, spec §8.1).
    """
    pt = check_exponent(graphs, p)
    vb = graphs.vertex_batch
    pv = pt[vb]
    f = psi_inv(u, pv)
    norm = p_norm_p(graphs, f, pt)
    R = p_energy(graphs, f, pt) / norm
    q = conjugate(pv)
    return (q / norm[vb]) * u.abs().clamp_min(eps) ** (1 / (pv - 1) - 1) * (p_laplacian(graphs, f, pt) - R[vb] * u)
