"""M-PGD (thesis Algorithm 2, spec §3): projected gradient descent on the transformed p-Rayleigh
quotient ``R~_p(t)`` over the linear subspace ``{t : Psi^T t = 0}`` of the graph union.

One :class:`PGDScheme` computes the next eigenvector of every graph of the batch at once (each
with its own ``p`` and basis); the loop freezes each graph when its relative change
``||t+ - t|| / ||t||`` falls below ``tol`` (4.49). Options beyond the thesis's fixed step, all
off by default (spec §3.3-§3.4): Armijo backtracking, a preconditioner (the weighted degree, or
the ``p = 2`` Laplacian, a Sobolev gradient), renormalisation of ``t`` to ``||t||_q = 1`` after
each step.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError
from ..linalg import add_diagonal, factorize
from ..loop import Scheme, State, item_sum
from ..structures.graphs import Graphs
from .nodal import check_period, nodal_step
from .plaplacian import (
    check_exponent,
    transformed_rayleigh_gradient,
    transformed_rayleigh_quotient,
)
from .subspace import project_out

PRECONDITIONERS = ("none", "degree", "laplacian")


def q_normalize(graphs: Graphs, u: Tensor, q: Tensor) -> Tensor:
    """``(N,)`` ``u / ||u||_q`` per graph (``q`` ``(B,)``)."""
    vb = graphs.vertex_batch
    norm = item_sum(u.abs() ** q[vb], vb, len(graphs)) ** (1 / q)
    return u / norm[vb]


class PGDScheme(Scheme):
    """Projected gradient ``t <- t - alpha P(M^{-1} P grad R~_p(t))`` with ``P = I - Psi Psi^T``.

    State: ``t`` ``(N,)`` (packed over the graphs), ``step`` ``(B,)`` the last accepted step.

    Args:
        graphs: B graphs (the items).
        p: ``(B,)`` exponents in ``(1, 2]`` (``> 2`` experimental: the chain-rule factor
            ``|t|^(r-1)`` is evaluated at ``max(|t|, eps)``).
        basis: ``(N, K)`` per-graph orthonormal basis of the transformed eigenvectors found so far.
        t0: ``(N,)`` start, projected onto the subspace here.
        alpha: step size (the largest trial step with ``line_search``).
        line_search: Armijo backtracking on ``R~_p`` (trial ``min(2 step, alpha)``).
        precondition: ``"none"``, ``"degree"`` (``M = diag(sum_j w_ij^(p/2))`` / its mean) or
            ``"laplacian"`` (``M = L + sigma I`` with ``L`` the ``D - W`` of the weights
            ``w^(p/2)`` and ``sigma = 1e-6 max diag L``, factorised once: the energy's ``p = 2``
            Hessian, so the step no longer shrinks with the mesh spacing; on a 10,242-vertex
            bench mesh at p = 1.5, from the p = 2 f2, ``R_p`` is 0.0093015 after 300 steps,
            against 0.0094 for the plain step after 1000). The direction is ``P M^{-1} P grad``.
        renormalize: rescale ``t`` to ``||t||_q = 1`` after each step (``R~`` is scale invariant).
        nodal_every: every ``nodal_every`` steps, :func:`~torchsurf.spectral.nodal.nodal_step`
            (0: off, the thesis).
    """

    main_key = "t"

    def __init__(self, graphs: Graphs, p: Tensor, basis: Tensor, t0: Tensor, alpha: float = 0.05,
                 line_search: bool = False, precondition: str = "none", renormalize: bool = False,
                 armijo_c1: float = 1e-4, shrink: float = 0.5, max_backtracks: int = 30, eps: float = 1e-12,
                 nodal_every: int = 0):
        self.graphs, self.p, self.basis = graphs, check_exponent(graphs, p), basis
        self.n_items = len(graphs)
        self.vb = graphs.vertex_batch
        self.q = self.p / (self.p - 1)
        self.t0 = q_normalize(graphs, project_out(basis, t0, self.vb, self.n_items), self.q)
        self.alpha, self.line_search, self.renormalize = alpha, line_search, renormalize
        self.c1, self.shrink, self.max_backtracks = armijo_c1, shrink, max_backtracks
        self.nodal_every = check_period(nodal_every, "M-PGD")
        self.eps = eps if bool((self.p > 2).any()) else 0.0
        if precondition not in PRECONDITIONERS:
            raise InputError(f"M-PGD precondition must be one of {PRECONDITIONERS}, got {precondition!r}")
        self.precond = None
        wp = None if precondition == "none" else graphs.weights ** (self.p[graphs.edge_batch] / 2)
        if precondition == "degree":
            deg = torch.zeros(graphs.n_verts, dtype=wp.dtype, device=wp.device) \
                .index_add_(0, graphs.edges[:, 0], wp).index_add_(0, graphs.edges[:, 1], wp)
            mean = item_sum(deg, self.vb, self.n_items) / graphs.num_verts_per_graph.to(deg)
            scale = deg / mean[self.vb]
            self.precond = lambda g: g / scale
        elif precondition == "laplacian":
            L = Graphs(graphs.edges, wp, graphs.vertex_ptr).laplacian()
            self.precond = factorize(add_diagonal(L, 1e-6 * float(L.values().abs().max()))).solve

    def item_index(self):
        return {"t": self.vb, "steps": None}

    def init(self) -> State:
        return {"t": self.t0.clone(), "step": torch.full((self.n_items,), self.alpha, dtype=self.t0.dtype,
                                                        device=self.t0.device),
                "steps": torch.zeros((), dtype=torch.long, device=self.t0.device)}

    def _direction(self, t: Tensor) -> tuple[Tensor, Tensor]:
        """Projected gradient ``Pg`` and descent direction ``d`` (``<Pg, d> >= 0``), ``(N,)`` each."""
        g = project_out(self.basis, transformed_rayleigh_gradient(self.graphs, t, self.p, self.eps), self.vb,
                        self.n_items)
        if self.precond is None:
            return g, g
        return g, project_out(self.basis, self.precond(g), self.vb, self.n_items)

    def step(self, state: State, active: Tensor) -> State:
        t = state["t"]
        g, d = self._direction(t)
        if not self.line_search:
            step = state["step"]
            new = t - step[self.vb] * d
        else:
            step = torch.clamp(2 * state["step"], max=self.alpha)
            R0 = transformed_rayleigh_quotient(self.graphs, t, self.p)
            slope = item_sum(g * d, self.vb, self.n_items)
            todo = torch.ones_like(active)
            for _ in range(self.max_backtracks):
                new = t - step[self.vb] * d
                ok = transformed_rayleigh_quotient(self.graphs, new, self.p) <= R0 - self.c1 * step * slope
                todo = todo & ~ok
                if not bool(todo.any()):
                    break
                step = torch.where(todo, step * self.shrink, step)
            new = t - step[self.vb] * d
        steps = state["steps"] + 1
        if self.nodal_every and int(steps) % self.nodal_every == 0:
            new = nodal_step(self.graphs, new, self.p, self.basis)[0]
        if self.renormalize:
            new = q_normalize(self.graphs, new, self.q)
        return {"t": new, "step": step, "steps": steps}

    def energies(self, state: State) -> Tensor:
        return transformed_rayleigh_quotient(self.graphs, state["t"], self.p)
