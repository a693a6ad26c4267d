"""M-ADMM (thesis Algorithm 4, spec §4): two-block ADMM for ``min I~(t)`` over the subspace
``{Psi^T t = 0}`` intersected with the q-sphere ``S_q``, batched over a graph union.

Splitting (4.50)-(4.55): ``g1 = t``, ``g2 = S t`` (values at the first, then the second end of
every edge), ``F = indicator of the subspace``, ``G = indicator(S_q)(g1) + G_2(g2)`` with
``G_2 = sum_e w_e^(p/2) H_p(g2_e, g2_{e+m})`` (no ``1/p``: the scale ``beta = 5`` refers to).
One iteration: the ``D``-weighted projection (t-step, ``D = I + S^T S = diag(1 + valence)``),
Sq-GPM (g1, warm-started at the previous ``g1``), the per-edge proximal maps (g2, the
previous ``g2`` among the candidates) and the dual ascent.

Restart (a safeguard, not in the thesis): the splitting is non-convex (``S_q``), and from the
``rho = 0`` start the early iterates can fall into a sign-flip cycle in which ``g1`` jumps to
the antipode (``<g1+, g1> < 0``) and ``t`` never meets it (period 3 on the 258-vertex
octahedron sphere at p = 2, beta = 5, for 6 of 8 random starts). A graph whose ``g1`` flips
restarts from its current ``t`` (``g1 = t / ||t||_q``, ``g2 = S t``, ``rho = 0``), as from a new
``t0``; at a converging run ``g1`` moves continuously, so a restart never fires there.

Known limit (of the thesis's splitting, not of the sub-solvers): for ``p`` in (1.5, 2)
(``r = 1/(p-1)`` in (1, 2)) an eigenvector with exact zeros (a nodal line through vertices, as
for the symmetric f2 of the square grid) is not a fixed point. Near ``z = 0`` an edge copy sees
``H_p`` like ``-c psi_r(z)``, concave with unbounded curvature on one side, so the exact prox
moves the copy off 0 by about ``(c r / beta)^(1/(2-r))`` whatever ``rho`` is. The iterates then
cycle close to the eigenvector (square, p = 1.8, beta = 5: RMSR periodically between 4e-6 and 3e-5, repeating
every 30 iterations). A larger ``beta`` shrinks the cycle but slows the approach in proportion.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..loop import Scheme, State, item_norm, item_sum, relative_change
from ..structures.graphs import Graphs
from .pgd import q_normalize
from .plaplacian import check_exponent, transformed_rayleigh_quotient
from .prox import edge_prox, project_q_sphere
from .subspace import project_out


class ADMMScheme(Scheme):
    """M-ADMM for the next eigenvector of every graph of a union.

    State (packed): ``t``, ``g1``, ``rho1`` ``(N,)``; ``g2``, ``rho2`` ``(2M,)``.
    Start (spec §4.6): ``t0`` projected and q-normalised, ``g1 = t0``, ``g2 = S t0``,
    ``rho = 0``. Residual: ``max(||t+ - t|| / ||t||, ||A t - g|| / ||A t||)`` per graph: the
    thesis's relative change (4.49) plus the primal residual, which rules out the false stop
    of the first iteration (where ``t+ = t0`` exactly).

    Args:
        graphs: B graphs; p: ``(B,)`` exponents in ``(1, 2]``.
        dbasis: ``(N, K)`` per-graph orthonormal basis of ``D^{-1/2} Phi~`` (so that the
            t-step is ``D^{-1/2} (I - Q Q^T) D^{-1/2} h``, spec §4.2).
        t0: ``(N,)`` start.
        beta: penalty; sq_alpha, sq_tol, sq_max_iter: Sq-GPM settings; prox: keyword
            arguments of :func:`~torchsurf.spectral.prox.edge_prox`.
        restart: restart a graph whose ``g1`` flips sign (module docstring); ``False``: the
            thesis's iteration as is.
    """

    main_key = "t"

    def __init__(self, graphs: Graphs, p: Tensor, dbasis: Tensor, t0: Tensor, beta: float = 5.0,
                 sq_alpha: float = 1.0, sq_tol: float = 1e-12, sq_max_iter: int = 100, prox: dict | None = None,
                 restart: bool = True):
        self.graphs, self.p, self.dbasis = graphs, check_exponent(graphs, p), dbasis
        self.n_items = len(graphs)
        self.vb, self.eb = graphs.vertex_batch, graphs.edge_batch
        self.eb2 = torch.cat([self.eb, self.eb])
        self.q = self.p / (self.p - 1)
        self.beta, self.restart = beta, restart
        self.sq = {"alpha": sq_alpha, "tol": sq_tol, "max_iter": sq_max_iter}
        self.prox = prox or {}
        self.sqrt_d = torch.sqrt(1 + graphs.valence().to(t0))
        self.i, self.j = graphs.edges[:, 0], graphs.edges[:, 1]
        pe = self.p[self.eb]
        self.pe = pe
        self.gamma = beta / graphs.weights ** (pe / 2)
        u = self.sqrt_d * t0
        self.t0 = q_normalize(graphs, project_out(dbasis, u, self.vb, self.n_items) / self.sqrt_d, self.q)

    def item_index(self):
        return {"t": self.vb, "g1": self.vb, "rho1": self.vb, "g2": self.eb2, "rho2": self.eb2}

    def _select(self, t: Tensor) -> Tensor:
        """``S t`` ``(2M,)``."""
        return torch.cat([t[self.i], t[self.j]])

    def _select_adjoint(self, x: Tensor) -> Tensor:
        """``S^T x`` ``(N,)``: scatter-add of the two halves at the first / second edge ends."""
        m = self.i.shape[0]
        return torch.zeros(self.graphs.n_verts, dtype=x.dtype, device=x.device) \
            .index_add_(0, self.i, x[:m]).index_add_(0, self.j, x[m:])

    def _start(self, t: Tensor) -> State:
        """ADMM state started at ``t`` (spec §4.6): ``g1 = t / ||t||_q``, ``g2 = S t``, ``rho = 0``."""
        g2 = self._select(t)
        return {"t": t.clone(), "g1": q_normalize(self.graphs, t, self.q), "g2": g2, "rho1": torch.zeros_like(t),
                "rho2": torch.zeros_like(g2)}

    def init(self) -> State:
        return self._start(self.t0)

    def step(self, state: State, active: Tensor) -> State:
        b = self.beta
        h = (state["g1"] - state["rho1"] / b) + self._select_adjoint(state["g2"] - state["rho2"] / b)
        t = project_out(self.dbasis, h / self.sqrt_d, self.vb, self.n_items) / self.sqrt_d
        g1 = project_q_sphere(t + state["rho1"] / b, self.q, self.vb, self.n_items, state["g1"], **self.sq)
        st = self._select(t)
        s = st + state["rho2"] / b
        m = self.i.shape[0]
        z1, z2 = edge_prox(s[:m], s[m:], self.gamma, self.pe, (state["g2"][:m], state["g2"][m:]), **self.prox)
        g2 = torch.cat([z1, z2])
        new = {"t": t, "g1": g1, "g2": g2, "rho1": state["rho1"] + b * (t - g1), "rho2": state["rho2"] + b * (st - g2)}
        if self.restart:
            flip = item_sum(g1 * state["g1"], self.vb, self.n_items) < 0
            if bool(flip.any()):
                fresh = self._start(t)
                new = {key: torch.where(flip[self.item_index()[key]], fresh[key], val) for key, val in new.items()}
        return new

    def residuals(self, state: State, prev: State) -> Tensor:
        change = relative_change(state["t"], prev["t"], self.vb, self.n_items)
        st = self._select(state["t"])
        primal = torch.sqrt(item_norm(state["t"] - state["g1"], self.vb, self.n_items) ** 2
                            + item_norm(st - state["g2"], self.eb2, self.n_items) ** 2)
        scale = torch.sqrt(item_norm(state["t"], self.vb, self.n_items) ** 2 + item_norm(st, self.eb2, self.n_items) ** 2)
        return torch.maximum(change, primal / scale)

    def energies(self, state: State) -> Tensor:
        return transformed_rayleigh_quotient(self.graphs, state["t"], self.p)
