"""Linear osmosis on weighted graphs and meshes (thesis §5.5; spec ch. 5-6 §3, ch. 7 §0).

On a :class:`~torchsurf.structures.Graphs` batch (a disjoint union, e.g. the edge graphs of a
mesh batch from :func:`torchsurf.ops.mesh_graph`) with weights ``w_ij > 0`` the operator is
(5.22), with the thesis's factor-2 convention,

    (A u)_i = sum_j [2 w_ij (u_j - u_i) - sqrt(w_ij) d_ij (u_i + u_j)]
            = sum_j 2 w_ij [(1 - theta_ij) u_j - (1 + theta_ij) u_i],   theta_ij = d_ij / (2 sqrt w_ij),

i.e. :class:`~torchsurf.osmosis.flux.EdgeFlux` with conductance ``2 w``. The canonical drift
(5.23) of a reference ``v > 0`` is ``theta_ij = (v_j - v_i) / (v_j + v_i)`` (:func:`graph_theta`):
then ``A v = 0`` exactly and the steady state is ``(mean(u0) / mean(v)) v`` on every connected
component (columns of ``A`` sum to 0, so each component's mass is conserved). Any drift with
``|theta| <= 1`` (0 on masked edges, the mean of two canonical drifts in a transition band)
keeps the off-diagonals ``>= 0``: mass and positivity hold for the implicit scheme at every
``tau`` and for the explicit one below ``1 / max_i |a_ii|``.

Dirichlet variant (spec ch. 7 §0): nodes in ``fixed`` keep their initial values ``g``; the free
nodes evolve by ``u_F' = A_FF u_F + A_FB g`` (mass is then not conserved). Data are channels
``(N, C)`` sharing the graph, each with its own drift.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch
from torch import Tensor

from ..errors import InputError, SolverError, StabilityError
from ..linalg import to_scipy
from ..loop import RunResult, Scheme, item_norm, relative_change, run
from ..structures.graphs import Graphs, component_labels
from .drift import canonical_theta
from .flux import EdgeFlux
from .schemes import lu_factor, threaded

GRAPH_SCHEMES = ("implicit", "explicit")


def _check_graph(graph) -> Graphs:
    if not isinstance(graph, Graphs):
        raise InputError(f"graph osmosis takes a torchsurf.structures.Graphs batch, got {type(graph).__name__}")
    return graph


def _check_field(graph: Graphs, u: Tensor, name: str, positive: bool = True) -> Tensor:
    if not isinstance(u, Tensor) or u.dim() != 2 or u.shape[0] != graph.n_verts:
        raise InputError(f"{name} must be an (N, C) tensor with N = {graph.n_verts} graph nodes, got "
                         f"{tuple(u.shape) if isinstance(u, Tensor) else type(u).__name__}")
    if not bool(torch.isfinite(u).all()):
        raise InputError(f"{name} has non-finite values")
    u = u.to(torch.float64 if not u.is_floating_point() else u.dtype)
    if positive and bool((u <= 0).any()):
        bad = (u <= 0).any(1).nonzero()[:5, 0].tolist()
        raise InputError(f"{name} must be > 0 (min {float(u.min()):.3g} at nodes {bad}...); add an offset "
                         "(u - m with m = min - eps, spec ch. 7 (7.10))")
    return u


def graph_theta(graph: Graphs, v: Tensor) -> Tensor:
    """Canonical drift (5.23) of a positive reference ``v (N, C)``: ``theta (C, M)`` on the edges
    ``i -> j`` of ``graph.edges`` (``theta_ij = (v_j - v_i) / (v_j + v_i)``, so ``A v = 0``)."""
    v = _check_field(_check_graph(graph), v, "reference v")
    return canonical_theta(v.T, graph.edges.T)


def _check_theta(graph: Graphs, theta: Tensor, channels: int, dtype) -> Tensor:
    """``theta`` as ``(C, M)`` on the graph's device and ``dtype``, ``|theta| <= 1``."""
    M = graph.edges.shape[0]
    if not isinstance(theta, Tensor) or theta.shape not in ((channels, M), (M,)):
        raise InputError(f"theta must be ({channels}, {M}) or ({M},), got "
                         f"{tuple(theta.shape) if isinstance(theta, Tensor) else type(theta).__name__}")
    theta = theta.to(device=graph.device, dtype=dtype).expand(channels, M)
    if not bool(torch.isfinite(theta).all()) or bool((theta.abs() > 1 + 1e-12).any()):
        raise InputError("theta must be finite with |theta| <= 1 (non-negative off-diagonals, Prop. 5.5.3); "
                         f"max |theta| = {float(theta.abs().max()):.6g}")
    return theta


def _check_fixed(graph: Graphs, fixed) -> Tensor:
    n = graph.n_verts
    if fixed is None:
        return torch.zeros(n, dtype=torch.bool, device=graph.device)
    fixed = torch.as_tensor(fixed, device=graph.device)
    if fixed.dtype != torch.bool or fixed.shape != (n,):
        raise InputError(f"fixed must be an ({n},) bool node mask, got {fixed.dtype} {tuple(fixed.shape)}")
    return fixed


class GraphOsmosis:
    """The operators ``A_c`` of one graph batch and drift (module doc).

    Args:
        graph: the batch; theta: ``(C, M)`` drift on ``graph.edges`` (or ``(M,)`` shared).
        channels: ``C``; fixed: ``(N,)`` bool Dirichlet nodes or ``None``.

    Attributes:
        flux: the :class:`EdgeFlux` on ``graph.edges``; c, theta: ``(C, M)`` coefficients.
    """

    def __init__(self, graph: Graphs, theta: Tensor, channels: int, fixed: Tensor | None = None):
        self.graph = _check_graph(graph)
        self.theta = _check_theta(graph, theta, channels, graph.dtype)
        self.c = (2.0 * graph.weights).expand_as(self.theta)
        self.flux = EdgeFlux(graph.edges.T, graph.n_verts)
        self.fixed = _check_fixed(graph, fixed)
        self.free = ~self.fixed

    def apply(self, u: Tensor) -> Tensor:
        """``A u`` ``(N, C)`` of ``u (N, C)`` (every row, fixed nodes included)."""
        return self.flux.apply(u.T, self.c, self.theta).T

    def diagonal(self) -> Tensor:
        """``a_ii`` ``(N, C)`` (``<= 0``)."""
        return self.flux.diagonal(self.c, self.theta).T

    def matrix(self, channel: int) -> scipy.sparse.csr_matrix:
        """``A_c`` of one channel as a scipy CSR ``(N, N)``."""
        return to_scipy(self.flux.matrix(self.c[channel], self.theta[channel])).tocsr()

    def free_residual(self, u: Tensor) -> Tensor:
        """``||(A u)_F|| / ||u_F||`` per graph ``(B,)`` (the free rows; spec ch. 7 §0 [D])."""
        g, free = self.graph, self.free[:, None].to(u.dtype)
        Au = self.apply(u) * free
        vb = g.vertex_batch
        return item_norm(Au, vb, len(g)) / item_norm(u * free, vb, len(g)).clamp_min(torch.finfo(u.dtype).tiny)


class GraphOsmosisScheme(Scheme):
    """EXP ``u^{k+1} = (I + tau A) u^k`` or IMP ``(I - tau A) u^{k+1} = u^k`` on the free nodes,
    one loop item per graph of the batch; residual (7.14) ``||u^{k+1} - u^k||_F / ||u^k||_F``
    over the graph's nodes and channels.

    IMP factors ``(I - tau A_c)_FF`` once per graph and channel (SuperLU, COLAMD ordering, diagonal
    pivots: the matrix is a column diagonally dominant M-matrix) and solves the active graphs'
    systems on threads; the solves run on the CPU (a CUDA state is copied there and back).
    EXP is device-native and checks ``tau * max_i |a_ii| <= 1`` once (the operator is constant).

    State: ``{"u": (N, C)}`` packed over the graphs (``item_index``: ``graph.vertex_batch``).
    """

    main_key = "u"

    def __init__(self, model: GraphOsmosis, u0: Tensor, tau: float, scheme: str = "implicit"):
        if scheme not in GRAPH_SCHEMES:
            raise InputError(f"scheme must be one of {GRAPH_SCHEMES}, got {scheme!r}")
        if not (isinstance(tau, (int, float)) and not isinstance(tau, bool) and np.isfinite(tau) and tau > 0):
            raise InputError(f"tau must be a finite number > 0, got {tau!r}")
        self.model, self.u0, self.tau, self.scheme = model, u0, float(tau), scheme
        self.n_items = len(model.graph)
        self._vb = model.graph.vertex_batch
        if scheme == "explicit":
            worst = float((model.diagonal().abs() * model.free[:, None]).max()) if u0.numel() else 0.0
            if tau * worst > 1.0 + 1e-12:
                raise StabilityError(f"explicit graph osmosis: tau = {tau:.6g} exceeds the stability bound "
                                     f"1/max|a_ii| = {1.0 / worst:.6g}; lower tau or use scheme='implicit'")
        else:
            ptr = model.graph.vertex_ptr.tolist()
            free = model.free.cpu().numpy()
            # free node ids of each graph; one factor per (graph, channel), only active graphs solved
            self._nodes = [lo + np.nonzero(free[lo:hi])[0] for lo, hi in pairwise(ptr)]
            eye = scipy.sparse.identity(model.graph.n_verts, format="csr")
            systems = [(eye - self.tau * model.matrix(c)).tocsr() for c in range(u0.shape[1])]
            jobs = [(b, c) for b in range(self.n_items) for c in range(u0.shape[1])]
            factors = threaded(lambda job: lu_factor(systems[job[1]][self._nodes[job[0]]][:, self._nodes[job[0]]],
                                                     "COLAMD") if self._nodes[job[0]].size else None, jobs)
            self._factors = dict(zip(jobs, factors))
            # the fixed values enter the free rows as the constant source tau A_FB g
            g = u0 * model.fixed[:, None].to(u0.dtype)
            self._source = self.tau * model.apply(g) * model.free[:, None].to(u0.dtype)

    def item_index(self):
        return {"u": self._vb}

    def init(self):
        return {"u": self.u0.clone()}

    def step(self, state, active):
        u, m = state["u"], self.model
        if self.scheme == "explicit":
            return {"u": u + self.tau * m.apply(u) * m.free[:, None].to(u.dtype)}
        rhs = (u + self._source).cpu().numpy()
        jobs = [(b, c) for b in active.nonzero()[:, 0].tolist() for c in range(u.shape[1]) if self._nodes[b].size]
        solutions = threaded(lambda job: self._factors[job].solve(np.ascontiguousarray(rhs[self._nodes[job[0]], job[1]])),
                             jobs)
        out = u.cpu().numpy().copy()
        for (b, c), x in zip(jobs, solutions):
            out[self._nodes[b], c] = x
        return {"u": torch.from_numpy(out).to(u)}

    def residuals(self, state, prev):
        return relative_change(state["u"], prev["u"], self._vb, self.n_items)


@dataclass
class GraphOsmosisResult:
    """Outcome of :func:`evolve_graph`.

    Attributes:
        u: ``(N, C)`` final state.
        iterations, converged: ``(B,)`` per graph (CPU).
        residual: ``(B,)`` ``||(A u)_F|| / ||u_F||`` at ``u`` (how stationary the result is).
        mass0, mass: ``(B, C)`` channel sums of ``u0`` and ``u`` (equal without fixed nodes).
        run: the loop's :class:`~torchsurf.loop.RunResult`.
    """

    u: Tensor
    iterations: Tensor
    converged: Tensor
    residual: Tensor
    mass0: Tensor
    mass: Tensor
    run: RunResult

    def report(self) -> dict:
        """JSON-ready summary (per graph)."""
        return {"iterations": self.iterations.tolist(), "converged": self.converged.tolist(),
                "residual": self.residual.tolist(), "mass0": self.mass0.tolist(), "mass": self.mass.tolist(),
                "stop_reason": self.run.stop_reason, "seconds": self.run.elapsed}


def evolve_graph(graph: Graphs, u0: Tensor, theta: Tensor, tau: float = 1e3, scheme: str = "implicit",
                 tol: float = 1e-8, max_steps: int = 200, fixed: Tensor | None = None,
                 progress: bool = False) -> GraphOsmosisResult:
    """Evolve graph osmosis from ``u0`` until the stop rule (7.14) or ``max_steps``.

    Args:
        graph: the :class:`~torchsurf.structures.Graphs` batch (``B`` graphs, ``N`` nodes).
        u0: ``(N, C)`` initial data ``> 0`` (offset by the caller, spec (7.10)).
        theta: ``(C, M)`` (or ``(M,)``) drift, ``|theta| <= 1``; :func:`graph_theta` for the
            canonical one.
        tau: time step (IMP: any ``> 0``; EXP: at most ``1 / max |a_ii|``).
        scheme: ``"implicit"`` (default) or ``"explicit"``.
        tol: per-graph relative change ``||u^{k+1} - u^k||_F / ||u^k||_F`` that stops it.
        fixed: ``(N,)`` bool Dirichlet nodes (they keep ``u0``), or ``None``.

    Raises:
        InputError: shapes, non-positive data, ``|theta| > 1``. StabilityError: EXP above its bound.
    """
    graph = _check_graph(graph)
    u0 = _check_field(graph, u0, "u0").to(graph.device)
    model = GraphOsmosis(graph, theta, u0.shape[1], fixed)
    s = GraphOsmosisScheme(model, u0, tau, scheme)
    result = run(s, max_iter=max_steps, tol=tol, progress=progress)
    u = result.state["u"]
    return GraphOsmosisResult(u, result.iterations, result.converged, model.free_residual(u).cpu(),
                              channel_mass(graph, u0).cpu(), channel_mass(graph, u).cpu(), result)


def channel_mass(graph: Graphs, u: Tensor) -> Tensor:
    """``(B, C)`` sums of ``u (N, C)`` over each graph's nodes (conserved without fixed nodes)."""
    return torch.zeros(len(graph), u.shape[1], dtype=u.dtype, device=u.device).index_add_(0, graph.vertex_batch, u)


def graph_steady_state(graph: Graphs, u0: Tensor, theta: Tensor, fixed: Tensor | None = None) -> Tensor:
    """The ``tau -> inf`` limit of :func:`evolve_graph`, by one direct solve per channel.

    Without fixed nodes: ``A u = 0`` with, on each connected component, one row replaced by its
    mass ``sum u = sum u0``. With fixed nodes: ``A_FF u_F = -A_FB g`` (``g = u0`` on the fixed
    nodes), plus the mass row on components that hold no fixed node.

    Returns: ``(N, C)`` (on ``u0``'s device).
    """
    graph = _check_graph(graph)
    u0 = _check_field(graph, u0, "u0")
    model = GraphOsmosis(graph, theta, u0.shape[1], fixed)
    n = graph.n_verts
    comp = component_labels(graph.edges, n)
    fixed_np = model.fixed.cpu().numpy()
    g = u0.detach().cpu().numpy()
    anchored = np.zeros(comp.max() + 1, bool)
    anchored[comp[fixed_np]] = True
    # first node of every component without a fixed node carries the mass row
    first = np.full(comp.max() + 1, n)
    np.minimum.at(first, comp, np.arange(n))
    mass_rows = first[~anchored]
    # replaced rows: identity on fixed nodes, the component's indicator on its mass row
    replace = fixed_np.copy()
    replace[mass_rows] = True
    fixed_idx = np.nonzero(fixed_np)[0]
    members = np.nonzero(~anchored[comp])[0]
    rows = np.concatenate([fixed_idx, first[comp[members]]])
    cols = np.concatenate([fixed_idx, members])
    R = scipy.sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    keep = scipy.sparse.diags((~replace).astype(float))
    out = np.empty_like(g)
    for ch in range(g.shape[1]):
        rhs = np.zeros(n)
        rhs[fixed_np] = g[fixed_np, ch]
        rhs[mass_rows] = np.bincount(comp, weights=g[:, ch])[comp[mass_rows]]
        x = scipy.sparse.linalg.spsolve((keep @ model.matrix(ch) + R).tocsc(), rhs)
        if not np.all(np.isfinite(x)):
            raise SolverError(f"graph_steady_state: channel {ch}: the steady-state system is singular")
        out[:, ch] = x
    return torch.from_numpy(out).to(u0)
