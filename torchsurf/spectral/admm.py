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

Adaptive edge penalties (``edge_penalty="adaptive"``, an option, not in the thesis) raise
``beta`` only where the cycle lives. ADMM may give every constraint its own penalty: edge ``e``'s
copy ``g2_e = S_e t`` gets ``beta_e`` (prox weight ``gamma_e = beta_e / w_e^(p/2)``, dual step
``beta_e``), and the t-step's ``D = I + S^T diag(beta_e / beta) S`` stays diagonal. Every
:data:`ADAPT_EVERY` iterations an edge whose primal residual ``|S_e t - g2_e|`` exceeds
:data:`ADAPT_RATIO` times its graph's median (and is not negligible) doubles its ``beta_e``, up to
:data:`ADAPT_CAP` ``beta``. On the square at p = 1.8, from psi_p of the p = 2 f2, 100 of 616 edges
are raised (56 of the 70 at f2's nodal line, and all edges raised to the cap are there), and
RMSR is 2.3e-8 after 2000 iterations instead of cycling at 4e-6 - 3e-5.

Over-relaxation (``relaxation = a``, an option, not in the thesis; Boyd et al. 2011, §3.4.3): the
g-steps and the dual step see ``a A t + (1 - a) g`` in place of ``A t`` (``A = [I; S]``). On the
square from psi_p of the p = 2 f2, ``a = 1.6`` reaches RMSR 1e-4 / 1e-6 in 125 / 725 iterations
at p = 1.8 (``a = 1``: 250 / 1325), in 400 / 800 at p = 1.5 (625 / 1275), and 1e-3 in 875 at
p = 1.2 (1400).

Nodal-vertex descent (``nodal_every = n``, an option, not in the thesis): every ``n`` iterations
:func:`~torchsurf.spectral.nodal.nodal_step` moves the vertices pinned near ``f = 0`` by the change
of variables; a graph it improves continues with ``g1 = t / ||t||_q``, ``g2 = S t`` and its
multipliers.

Residual balancing (``residual_balancing``, an option, not in the thesis; Boyd et al. 2011,
§3.4.1): every :data:`BALANCE_EVERY` iterations each graph's penalties (``beta`` and every
``beta_e``) are doubled where the primal residual ``||A t - g||`` exceeds :data:`BALANCE_RATIO` times
the dual one ``||beta A^T (g+ - g)||`` and halved in the opposite case (``rho`` is the unscaled
multiplier, so it needs no rescaling; the t-step's ``D`` depends only on the ratios
``beta_e / beta``). The thesis's ``beta = 5`` suits its 225-vertex square, where ``R_p`` and
``||t||_2^2`` (at ``||t||_q = 1``) are of order 0.1 and 6; on a 10,242-vertex bench mesh they are
0.01 and 22, the penalty dominates by about 50x more, and M-ADMM crawls (p = 1.5, from the p = 2
f2: ``R_p`` 0.009649 after 150 iterations). Balancing settles at ``beta / 16`` within 50
iterations and reaches 0.009449 (0.009299 after 700, below M-PGD's converged 0.009303).
The splitting is non-convex, and a penalty too small makes it unstable even inside the balanced
band: on the 258-vertex octahedron sphere with relaxation 1.6, the start's transient halves
``beta`` three times, after which ``g`` leaves ``A t`` (at p = 1.5, ``R_p`` 0.475 and RMSR 0.12
after 200 iterations instead of 0.2995 and 1.5e-3). The augmented Lagrangian ``L_beta`` shows it:
a stable run lowers it up to fluctuations of about 6e-4 relative per check, an unstable one raises
it by 7e-3 to 4e-2 per check from the start of the drift. A graph whose ``L_beta`` rose by more than
:data:`BALANCE_UNSTABLE` relative since its last check doubles its penalties and keeps that scale
as its floor (it is never halved below it again); the sphere then settles at ``beta / 2``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..errors import InputError
from ..loop import Scheme, State, item_median, item_norm, item_sum, relative_change
from ..structures.graphs import Graphs
from .nodal import check_period, nodal_step
from .pgd import q_normalize
from .plaplacian import check_exponent, transformed_rayleigh_quotient
from .prox import edge_energy, edge_prox, project_q_sphere
from .subspace import project_out, scaled_basis

EDGE_PENALTIES = ("fixed", "adaptive")
#: adaptive edge penalties: check period (iterations), residual ratio to the graph's median, cap (x beta)
ADAPT_EVERY, ADAPT_RATIO, ADAPT_CAP = 50, 10.0, 32.0
#: residual balancing (Boyd et al. 2011, §3.4.1): period, primal / dual ratio, factor, range of the scale
BALANCE_EVERY, BALANCE_RATIO, BALANCE_FACTOR, BALANCE_RANGE = 10, 10.0, 2.0, (1e-4, 1e4)
#: relative rise of the augmented Lagrangian between two checks that marks a penalty too small
BALANCE_UNSTABLE = 5e-3
BALANCE_KEYS = ("kappa", "settled", "floor", "lagrangian")


class ADMMScheme(Scheme):
    """M-ADMM for the next eigenvector of every graph of a union.

    State (packed): ``t``, ``g1``, ``rho1`` ``(N,)``; ``g2``, ``rho2`` ``(2M,)``; ``beta_e`` ``(M,)``;
    ``kappa`` ``(B,)`` (penalty scale of each graph, 1 without residual balancing), ``settled``
    ``(B,)`` (its last balancing check kept it), ``floor`` ``(B,)`` (the scale it may not be
    halved below) and ``lagrangian`` ``(B,)`` (its ``L_beta`` at its last check).
    Start (spec §4.6): ``t0`` projected and q-normalised, ``g1 = t0``, ``g2 = S t0``,
    ``rho = 0``. Residual per graph: the larger of the thesis's relative change (4.49)
    ``||t+ - t|| / ||t||`` and the relative primal residual ``||A t - g|| / ||A t||`` (it rules
    out the false stop of the first iteration, where ``t+ = t0`` exactly); with residual
    balancing, at least 1 until the graph's last balancing check left its penalties as they were
    (a penalty too large lets the iterate move so little that the relative change is small long
    before convergence).

    Args:
        graphs: B graphs; p: ``(B,)`` exponents in ``(1, 2]``.
        basis: ``(N, K)`` per-graph orthonormal basis of ``Phi~`` (the t-step is
            ``D^{-1/2} (I - Q Q^T) D^{-1/2} h`` with ``Q`` an orthonormal basis of ``D^{-1/2} Phi~``,
            spec §4.2).
        t0: ``(N,)`` start.
        beta: penalty; sq_alpha, sq_tol, sq_max_iter: Sq-GPM settings; prox: keyword
            arguments of :func:`~torchsurf.spectral.prox.edge_prox`.
        restart: restart a graph whose ``g1`` flips sign (module docstring); ``False``: the
            thesis's iteration as is.
        edge_penalty: ``"fixed"`` (``beta`` on every edge, the thesis) or ``"adaptive"`` (module
            docstring).
        relaxation: over-relaxation factor in ``(0, 2)`` (module docstring; 1: the thesis).
        nodal_every: period of the nodal-vertex descent (module docstring; 0: off, the thesis).
        residual_balancing: scale each graph's penalties to balance its primal and dual residuals
            (module docstring; off: the thesis).
    """

    main_key = "t"

    def __init__(self, graphs: Graphs, p: Tensor, basis: Tensor, t0: Tensor, beta: float = 5.0,
                 sq_alpha: float = 1.0, sq_tol: float = 1e-12, sq_max_iter: int = 100, prox: dict | None = None,
                 restart: bool = True, edge_penalty: str = "fixed", relaxation: float = 1.0,
                 nodal_every: int = 0, residual_balancing: bool = False):
        if edge_penalty not in EDGE_PENALTIES:
            raise InputError(f"M-ADMM edge_penalty must be one of {EDGE_PENALTIES}, got {edge_penalty!r}")
        if not 0 < relaxation < 2:
            raise InputError(f"M-ADMM relaxation must lie in (0, 2), got {relaxation!r}")
        self.relaxation, self.balancing = relaxation, bool(residual_balancing)
        self.nodal_every = check_period(nodal_every, "M-ADMM")
        self.graphs, self.p, self.basis = graphs, check_exponent(graphs, p), basis
        self.adaptive = edge_penalty == "adaptive"
        self.n_items = len(graphs)
        self.vb, self.eb = graphs.vertex_batch, graphs.edge_batch
        self.eb2 = torch.cat([self.eb, self.eb])
        self.q = self.p / (self.p - 1)
        self.beta, self.restart = beta, restart
        self.sq = {"alpha": sq_alpha, "tol": sq_tol, "max_iter": sq_max_iter}
        self.prox = prox or {}
        self.i, self.j = graphs.edges[:, 0], graphs.edges[:, 1]
        self.pe = self.p[self.eb]
        self.weight = graphs.weights ** (self.pe / 2)  # w_e^(p/2), G_2's edge weight
        self.inv_weight = graphs.weights ** (-self.pe / 2)  # gamma_e = beta_e / w_e^(p/2)
        self.beta0 = torch.full_like(graphs.weights, beta).to(t0)
        self._weighting = None
        sqrt_d, dbasis = self._weighted(self.beta0)
        self.t0 = q_normalize(graphs, project_out(dbasis, sqrt_d * t0, self.vb, self.n_items) / sqrt_d, self.q)

    def _weighted(self, beta_e: Tensor) -> tuple[Tensor, Tensor]:
        """``sqrt(D)`` ``(N,)`` and the orthonormal basis of ``D^{-1/2} Phi~`` for edge penalties
        ``beta_e`` (``D = I + S^T diag(beta_e / beta) S``), recomputed only when they change."""
        if self._weighting is None or not torch.equal(self._weighting[0], beta_e):
            ratio = beta_e / self.beta
            sqrt_d = torch.sqrt(self._select_adjoint(torch.cat([ratio, ratio])) + 1)
            self._weighting = (beta_e, sqrt_d, scaled_basis(self.basis, 1 / sqrt_d, self.vb, self.n_items))
        return self._weighting[1:]

    def item_index(self):
        return {"t": self.vb, "g1": self.vb, "rho1": self.vb, "g2": self.eb2, "rho2": self.eb2, "beta_e": self.eb,
                **{key: torch.arange(self.n_items, device=self.vb.device) for key in BALANCE_KEYS}, "steps": None}

    def _select(self, t: Tensor) -> Tensor:
        """``S t`` ``(2M,)``."""
        return torch.cat([t[self.i], t[self.j]])

    def _select_adjoint(self, x: Tensor) -> Tensor:
        """``S^T x`` ``(N,)``: scatter-add of the two halves at the first / second edge ends."""
        m = self.i.shape[0]
        return torch.zeros(self.graphs.n_verts, dtype=x.dtype, device=x.device) \
            .index_add_(0, self.i, x[:m]).index_add_(0, self.j, x[m:])

    def _start(self, t: Tensor, beta_e: Tensor, balance: State) -> State:
        """ADMM state started at ``t`` (spec §4.6): ``g1 = t / ||t||_q``, ``g2 = S t``, ``rho = 0``;
        ``balance``: the balancing keys to carry over."""
        g2 = self._select(t)
        return {"t": t.clone(), "g1": q_normalize(self.graphs, t, self.q), "g2": g2, "rho1": torch.zeros_like(t),
                "rho2": torch.zeros_like(g2), "beta_e": beta_e, **balance}

    def init(self) -> State:
        kappa = torch.ones(self.n_items, dtype=self.t0.dtype, device=self.t0.device)
        balance = {"kappa": kappa, "settled": torch.full_like(kappa, not self.balancing, dtype=torch.bool),
                   "floor": torch.full_like(kappa, BALANCE_RANGE[0]),
                   "lagrangian": torch.full_like(kappa, torch.finfo(kappa.dtype).max)}
        return {**self._start(self.t0, self.beta0, balance), "steps": torch.zeros((), dtype=torch.long,
                                                                                 device=self.t0.device)}

    def _balance(self, state: State, new: State, b: Tensor, be2: Tensor, gap1: Tensor, gap2: Tensor,
                 dual: Tensor) -> State:
        """Residual balancing: ``kappa`` ``(B,)`` times :data:`BALANCE_FACTOR` on the graphs whose
        primal residual ``||(gap1, gap2)||`` (``A t - g``, relaxed) exceeds :data:`BALANCE_RATIO`
        times the dual one ``||dual||`` (``beta A^T (g+ - g)``) or which turned unstable (``L_beta``
        of ``new`` up by more than :data:`BALANCE_UNSTABLE`; the new scale becomes the graph's floor), divided
        by it where the dual one is that much larger and the floor allows."""
        kappa, floor = state["kappa"], state["floor"]
        primal = torch.sqrt(item_norm(gap1, self.vb, self.n_items) ** 2 + item_norm(gap2, self.eb2, self.n_items) ** 2)
        dual = item_norm(dual, self.vb, self.n_items)
        m = self.i.shape[0]
        r1, r2 = new["t"] - new["g1"], self._select(new["t"]) - new["g2"]
        split = self.weight * edge_energy(new["g2"][:m], new["g2"][m:], self.pe, self.q[self.eb])  # G_2(g2) per edge
        lagrangian = item_sum(split, self.eb, self.n_items) \
            + item_sum(new["rho1"] * r1 + 0.5 * b * r1 ** 2, self.vb, self.n_items) \
            + item_sum(new["rho2"] * r2 + 0.5 * be2 * r2 ** 2, self.eb2, self.n_items)
        unstable = lagrangian - state["lagrangian"] > BALANCE_UNSTABLE * lagrangian.abs()
        up = ((primal > BALANCE_RATIO * dual) | unstable) & (kappa <= BALANCE_RANGE[1] / BALANCE_FACTOR)
        down = (dual > BALANCE_RATIO * primal) & ~unstable & (kappa / BALANCE_FACTOR >= floor)
        scaled = torch.where(up, kappa * BALANCE_FACTOR, torch.where(down, kappa / BALANCE_FACTOR, kappa))
        return {"kappa": scaled, "settled": scaled == kappa, "floor": torch.where(unstable & up, scaled, floor),
                "lagrangian": lagrangian}

    def step(self, state: State, active: Tensor) -> State:
        kappa = state["kappa"]
        b, be = self.beta * kappa[self.vb], state["beta_e"] * kappa[self.eb]  # (N,), (M,)
        be2 = torch.cat([be, be])
        sqrt_d, dbasis = self._weighted(state["beta_e"])
        h = (state["g1"] - state["rho1"] / b) + self._select_adjoint(be2 * state["g2"] - state["rho2"]) / b
        t = project_out(dbasis, h / sqrt_d, self.vb, self.n_items) / sqrt_d
        a = self.relaxation
        t1 = t if a == 1 else a * t + (1 - a) * state["g1"]
        g1 = project_q_sphere(t1 + state["rho1"] / b, self.q, self.vb, self.n_items, state["g1"], **self.sq)
        st = self._select(t) if a == 1 else a * self._select(t) + (1 - a) * state["g2"]
        s = st + state["rho2"] / be2
        m = self.i.shape[0]
        z1, z2 = edge_prox(s[:m], s[m:], be * self.inv_weight, self.pe, (state["g2"][:m], state["g2"][m:]), **self.prox)
        g2 = torch.cat([z1, z2])
        steps = state["steps"] + 1
        adapt = self.adaptive and int(steps) % ADAPT_EVERY == 0
        new = {"t": t, "g1": g1, "g2": g2, "rho1": state["rho1"] + b * (t1 - g1), "rho2": state["rho2"] + be2 * (st - g2),
               "beta_e": self._adapt(state["beta_e"], st - g2, t) if adapt else state["beta_e"],
               **{key: state[key] for key in BALANCE_KEYS}, "steps": steps}
        if self.balancing and int(steps) % BALANCE_EVERY == 0:
            dual = b * (g1 - state["g1"]) + self._select_adjoint(be2 * (g2 - state["g2"]))  # A^T diag(beta) (g+ - g)
            new.update(self._balance(state, new, b, be2, t1 - g1, st - g2, dual))
        if self.restart:
            flip = item_sum(g1 * state["g1"], self.vb, self.n_items) < 0
            if bool(flip.any()):
                fresh = {**self._start(t, new["beta_e"], {key: new[key] for key in BALANCE_KEYS}), "steps": steps}
                index = self.item_index()
                new = {key: val if index[key] is None else torch.where(flip[index[key]], fresh[key], val)
                       for key, val in new.items()}
        if self.nodal_every and int(steps) % self.nodal_every == 0:
            t, moved = nodal_step(self.graphs, new["t"], self.p, self.basis)
            if bool(moved.any()):
                new = {**new, "t": t, "g1": torch.where(moved[self.vb], q_normalize(self.graphs, t, self.q), new["g1"]),
                       "g2": torch.where(moved[self.eb2], self._select(t), new["g2"])}
        return new

    def _adapt(self, beta_e: Tensor, gap: Tensor, t: Tensor) -> Tensor:
        """``beta_e`` doubled on the edges whose primal residual ``|S_e t - g2_e|`` (``gap``
        ``(2M,)``) exceeds :data:`ADAPT_RATIO` times their graph's median and ``1e-10 max|t|``."""
        m = beta_e.shape[0]
        res = torch.sqrt(gap[:m] ** 2 + gap[m:] ** 2)
        peak = torch.zeros(self.n_items, dtype=t.dtype, device=t.device).scatter_reduce(
            0, self.vb, t.abs(), "amax", include_self=False)
        grow = (res > ADAPT_RATIO * item_median(res, self.eb, self.n_items)[self.eb]) \
            & (res > 1e-10 * peak[self.eb]) & (beta_e < ADAPT_CAP * self.beta)
        return torch.where(grow, 2 * beta_e, beta_e)

    def residuals(self, state: State, prev: State) -> Tensor:
        change = relative_change(state["t"], prev["t"], self.vb, self.n_items)
        st = self._select(state["t"])
        primal = torch.sqrt(item_norm(state["t"] - state["g1"], self.vb, self.n_items) ** 2
                            + item_norm(st - state["g2"], self.eb2, self.n_items) ** 2)
        scale = torch.sqrt(item_norm(state["t"], self.vb, self.n_items) ** 2 + item_norm(st, self.eb2, self.n_items) ** 2)
        res = torch.maximum(change, primal / scale)
        return res if not self.balancing else torch.where(state["settled"], res, res.clamp_min(1.0))

    def energies(self, state: State) -> Tensor:
        return transformed_rayleigh_quotient(self.graphs, state["t"], self.p)
