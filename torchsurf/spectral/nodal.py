"""Nodal-vertex descent: coordinate steps on ``R_p`` at the vertices where the change of
variables ``t = psi_p(f)`` pins ``f`` near 0 (an option of both schemes, not in the thesis).

Why: ``f = psi_q(t)`` (``q = p / (p - 1)``) has ``df/dt = (q - 1) |t|^(q - 2)``, which vanishes at
``t = 0`` for ``p < 2``. So the ``t``-gradient of ``R~_p`` at a vertex with ``f_i`` near 0 is near
0 whatever that vertex's eigen-residual, and a vertex whose ``t_i`` is driven towards 0 approaches
it geometrically instead of crossing: a stationary point of the parametrisation, not of ``R_p``.
On the square grid at p = 1.5, M-ADMM's f3 from ``psi_p`` of the p = 2 f3 (which vanishes at 4
symmetric vertices) keeps ``f = 4e-7`` there (peak 0.06), with eigen-residual 7.5e-3 and RMSR
9.9e-4, for 10^4 iterations (the thesis reaches 5.5e-6).

The step works on ``f`` itself, where ``R_p`` is smooth at 0. A vertex is *pinned* when
``|f_i| < ratio * max_j |f_i - f_j|`` (``j`` its neighbours) and its eigen-residual exceeds
:data:`OUTLIER` times its graph's RMS residual (so the vertices of a nodal line that converges
are left alone). With its neighbours fixed and
``lambda = R_p(f)``, it moves to the minimiser of
``phi_i(x) = sum_j w_ij^(p/2) |x - f_j|^p - lambda |x|^p`` among the stationary points of ``phi_i``
(roots of the vertex's eigen-residual ``phi_i'(x) / p``) found by bisection in ``[a - s, 0]`` and
``[0, b + s]`` (``a, b`` the least and largest of ``f_i`` and its neighbours' values, ``s = b - a``),
if that lowers ``phi_i``. For one
vertex, ``phi_i(f_i) - phi_i(x)`` is the decrease of ``E_p(f) - lambda ||f||_p^p``, hence of
``R_p``; all pinned vertices move at once, so :func:`nodal_step` keeps the result only for the
graphs whose ``R~_p`` drops after the projection onto the constraints.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError
from ..loop import item_sum
from ..structures.graphs import Graphs
from .plaplacian import p_rayleigh_quotient, psi, psi_inv, transformed_rayleigh_quotient
from .subspace import project_out

#: bisection steps per root (the bracket shrinks to 2^-60 of its width)
BISECTION_STEPS = 60
#: a near-zero vertex is pinned only if its eigen-residual exceeds this multiple of its graph's RMS residual
OUTLIER = 3.0


def check_period(nodal_every, scheme: str) -> int:
    """``nodal_every`` (an int >= 0; 0: no step) of ``scheme``, else :class:`InputError`."""
    if isinstance(nodal_every, bool) or not isinstance(nodal_every, int) or nodal_every < 0:
        raise InputError(f"{scheme} nodal_every must be an int >= 0, got {nodal_every!r}")
    return nodal_every


def nodal_descent(graphs: Graphs, f: Tensor, p: Tensor, ratio: float = 0.1) -> Tensor:
    """``(N,)`` ``f`` after one simultaneous coordinate step at its pinned vertices (module docstring).

    Args:
        graphs: B graphs; f: ``(N,)`` packed vertex functions; p: ``(B,)`` exponents in ``(1, 2]``;
        ratio: near-zero threshold, ``|f_i|`` relative to the largest difference to a neighbour.
    """
    vb = graphs.vertex_batch
    e = graphs.edges
    src, dst = torch.cat([e[:, 0], e[:, 1]]), torch.cat([e[:, 1], e[:, 0]])
    pe = p[torch.cat([graphs.edge_batch, graphs.edge_batch])]
    wp = torch.cat([graphs.weights, graphs.weights]) ** (pe / 2)
    pv, lam = p[vb], p_rayleigh_quotient(graphs, f, p)[vb]

    def gather(values: Tensor, how: str) -> Tensor:
        return torch.zeros_like(f).scatter_reduce(0, src, values, how, include_self=False)

    def at_vertex(values: Tensor) -> Tensor:
        return torch.zeros_like(f).index_add_(0, src, values)

    def residual(x: Tensor) -> Tensor:
        return at_vertex(wp * psi(x[src] - f[dst], pe)) - lam * psi(x, pv)

    def phi(x: Tensor) -> Tensor:
        return at_vertex(wp * (x[src] - f[dst]).abs() ** pe) - lam * x.abs() ** pv

    r_f = residual(f)
    rms = (item_sum(r_f ** 2, vb, len(graphs)) / graphs.num_verts_per_graph.to(f)).sqrt()
    pinned = (f.abs() < ratio * gather((f[src] - f[dst]).abs(), "amax")) & (r_f.abs() > OUTLIER * rms[vb])
    if not bool(pinned.any()):
        return f
    zero = torch.zeros_like(f)
    best, best_phi = f, phi(f)
    slack = 1e-12 * at_vertex(wp * (f[src] - f[dst]).abs() ** pe)  # no moves by rounding at a fixed point
    low, high = torch.minimum(f, gather(f[dst], "amin")), torch.maximum(f, gather(f[dst], "amax"))
    low, high = low - (high - low), high + (high - low)  # room for a root beyond the neighbours (an extremum)
    for lo, hi in ((low, zero), (zero, high)):
        r_lo = residual(lo)
        bracketed = r_lo * residual(hi) < 0
        for _ in range(BISECTION_STEPS):
            mid = (lo + hi) / 2
            r_mid = residual(mid)
            left = (r_mid > 0) == (r_lo > 0)
            lo, r_lo, hi = torch.where(left, mid, lo), torch.where(left, r_mid, r_lo), torch.where(left, hi, mid)
        x = (lo + hi) / 2
        phi_x = phi(x)
        take = pinned & bracketed & (phi_x < best_phi - slack)
        best, best_phi = torch.where(take, x, best), torch.where(take, phi_x, best_phi)
    return best


def nodal_step(graphs: Graphs, t: Tensor, p: Tensor, basis: Tensor, ratio: float = 0.1) -> tuple[Tensor, Tensor]:
    """One nodal-vertex descent step on the transformed iterate ``t`` ``(N,)``, projected onto
    ``{Psi^T t = 0}`` (``basis`` ``(N, K)``, per-graph orthonormal).

    Returns:
        ``t`` ``(N,)`` (changed only on the graphs where a vertex moved and ``R~_p`` dropped) and
        those graphs ``(B,)``.
    """
    vb, B = graphs.vertex_batch, len(graphs)
    pv = p[vb]
    f = psi_inv(t, pv)
    stepped = nodal_descent(graphs, f, p, ratio)
    changed = item_sum((stepped != f).to(t.dtype), vb, B) > 0
    moved = project_out(basis, psi(stepped, pv), vb, B)
    better = changed & (transformed_rayleigh_quotient(graphs, moved, p) < transformed_rayleigh_quotient(graphs, t, p))
    return torch.where(better[vb], moved, t), better
