"""The incremental computation of the first K p-eigenpairs (spec §2.1-§2.3, (4.29)-(4.43)).

For ``k = 1, ..., K-1``: given the transformed eigenvectors ``t^(1..k) = psi_p(f^(1..k))``,
``f^(k+1) = psi_p^{-1}(t*)`` with ``t*`` minimising ``R~_p`` (M-PGD) or ``I~`` on ``S_q`` (M-ADMM)
under the linear constraint ``t ⊥ t^(1..k)`` (p-orthogonality of ``f``). ``f^(1)`` is the
constant ``(1/n)^(1/p)``. Each step is one :class:`~torchsurf.loop.Scheme` run for all graphs of
the union at once (each its own ``p``), with per-graph convergence; the outer loop over ``k`` is
sequential by nature.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from ..errors import InputError
from ..loop import run
from ..structures.graphs import Graphs, cat_graphs
from .admm import ADMMScheme
from .estimates import ols_eigenvalue, p_normalize, p_orthogonality
from .linear import laplacian_eigenpairs
from .params import SpectralParams, load_params
from .pgd import PGDScheme
from .plaplacian import (
    check_exponent,
    p_rayleigh_quotient,
    psi,
    psi_inv,
    transformed_rayleigh_quotient,
)
from .subspace import append_orthonormal


@dataclass
class EigenResult:
    """First ``K`` p-eigenpairs of each graph of a union (column 0: the constant).

    Attributes:
        f: ``(N, K)`` packed eigenvectors, ``||f||_p = 1`` per graph and column.
        p: ``(B,)`` exponents.
        lam_rp, lam_ols, rmsr: ``(B, K)`` ``R_p(f)``, the OLS eigenvalue and its RMSR (spec §5).
        porth: ``(B, K)`` ``max_{j < k} |<psi_p(f_k), psi_p(f_j)>|`` (the thesis's pOrth of the
            first ``k+1`` is the running maximum of a row).
        iterations: ``(B, K)`` long iterations per eigenvector (0 for the constant).
        converged: ``(B, K)`` bool, the stop rule met before ``max_iter``.
        seconds: ``(K,)`` wall time of each eigenvector's run (all graphs together; column 0,
            the constant, holds the set-up of :func:`p_eigenpairs`' ``p = 2`` starts).
        histories: the :class:`~torchsurf.loop.History` of each run (``K - 1`` entries).
    """

    f: Tensor
    p: Tensor
    lam_rp: Tensor
    lam_ols: Tensor
    rmsr: Tensor
    porth: Tensor
    iterations: Tensor
    converged: Tensor
    seconds: Tensor
    histories: list = field(default_factory=list)

    def report(self) -> list[dict]:
        """One JSON-ready dict per graph."""
        return [{"p": float(self.p[b]), "lambda_rp": self.lam_rp[b].tolist(), "lambda_ols": self.lam_ols[b].tolist(),
                 "rmsr": self.rmsr[b].tolist(), "porth": self.porth[b].tolist(),
                 "iterations": self.iterations[b].tolist(), "converged": self.converged[b].tolist(),
                 "seconds": self.seconds.tolist()} for b in range(self.p.numel())]


def random_start(graphs: Graphs, seed: int) -> Tensor:
    """``(N,)`` Gaussian start (no exact zeros, spec §8.3), reproducible from ``seed``."""
    g = torch.Generator().manual_seed(seed)
    return torch.randn(graphs.n_verts, generator=g, dtype=graphs.dtype).to(graphs.device)


def _scheme(graphs: Graphs, p: Tensor, basis: Tensor, t0: Tensor, prm: SpectralParams):
    if prm.method == "pgd":
        return PGDScheme(graphs, p, basis, t0, alpha=prm.alpha, line_search=prm.line_search,
                         precondition=prm.precondition, renormalize=prm.renormalize, nodal_every=prm.nodal_every)
    return ADMMScheme(graphs, p, basis, t0, beta=prm.beta, sq_alpha=prm.sq_alpha, sq_tol=prm.sq_tol,
                      sq_max_iter=prm.sq_max_iter, restart=prm.restart, edge_penalty=prm.edge_penalty,
                      relaxation=prm.relaxation, nodal_every=prm.nodal_every,
                      residual_balancing=prm.residual_balancing)


def p_eigenpairs(graphs: Graphs, p, k: int, params: SpectralParams | dict | str | None = None,
                 progress: bool = False, starts: list[Tensor] | None = None, **overrides) -> EigenResult:
    """The first ``k`` p-eigenpairs of every graph (see :func:`incremental_eigenpairs`), from
    random starts (``params.init = "random"``, the thesis), from ``psi_p`` of the ``p = 2``
    eigenvectors (``"p2"``) or by continuation in ``p`` (``"continuation"``, spec §7.6): the
    eigenpairs at ``p = 2`` (exact, :func:`~torchsurf.spectral.linear.laplacian_eigenpairs`),
    then at ``p`` moved in steps of ``params.continuation_step`` to each graph's ``p``, each
    level started from the previous level's eigenvectors ``t0 = psi_p(f)`` (intermediate levels
    run at most ``params.continuation_iter`` iterations); neither is in the thesis. Same
    arguments and result as :func:`incremental_eigenpairs`; ``EigenResult.iterations`` and
    ``seconds`` sum all levels, the ``p = 2`` eigensolve in ``seconds[0]``.
    """
    prm = load_params(params, overrides)
    pt = check_exponent(graphs, p)
    if prm.init == "random" or starts is not None or bool((pt == 2).all()):
        return incremental_eigenpairs(graphs, pt, k, prm, progress, starts)
    if prm.init == "p2":
        S = prm.n_starts
        tic = time.perf_counter()
        _, base = laplacian_eigenpairs(graphs, min(k + S - 1, int(graphs.num_verts_per_graph.min())))
        setup = time.perf_counter() - tic
        pv = pt[graphs.vertex_batch]
        cands = [[psi(base[:, i], pv) for i in range(j, min(j + S, base.shape[1]))] for j in range(1, k)]
        res = incremental_eigenpairs(graphs, pt, k, prm, progress, cands)
        res.seconds[0] += setup
        return res
    schedules = []
    for target in pt.tolist():
        step = prm.continuation_step if target < 2 else -prm.continuation_step  # p > 2: upwards from 2
        levels = [2.0] if target != 2 else []
        while levels and (levels[-1] - step - target) * step > 1e-9:
            levels.append(round(levels[-1] - step, 12))
        schedules.append(levels + [target])
    order = sorted({lv for sch in schedules for lv in sch}, key=lambda lv: abs(lv - 2))
    S = prm.n_starts
    K = min(k + S - 1, int(graphs.num_verts_per_graph.min())) if S > 1 else k  # spare columns feed the candidates
    F: dict[int, Tensor] = {}
    its = torch.zeros(len(graphs), K, dtype=torch.long)
    secs = torch.zeros(K, dtype=graphs.dtype)
    final: dict[int, tuple[EigenResult, int]] = {}
    for level in order:
        for final_level in (True, False):  # a graph's last level runs up to max_iter, earlier ones are capped
            items = [b for b, sch in enumerate(schedules) if level in sch and (sch[-1] == level) == final_level]
            if not items:
                continue
            if level == 2 and not final_level:  # the linear level: exact, by the eigensolver
                tic = time.perf_counter()
                sub = cat_graphs([graphs[b] for b in items])
                base = laplacian_eigenpairs(sub, K)[1]
                sub_ptr = sub.vertex_ptr.tolist()
                F.update({b: base[sub_ptr[i]:sub_ptr[i + 1]] for i, b in enumerate(items)})
                secs[0] += time.perf_counter() - tic
                continue
            sub = cat_graphs([graphs[b] for b in items])
            begin = None if items[0] not in F else [
                [torch.cat([psi(F[b][:, i], level) for b in items]) for i in range(j, min(j + S, K))]
                for j in range(1, K)]
            cap = prm.max_iter if final_level else min(prm.max_iter, prm.continuation_iter)
            res = incremental_eigenpairs(sub, level, K, prm.replace(max_iter=cap), progress, begin)
            sub_ptr = sub.vertex_ptr.tolist()
            for i, b in enumerate(items):
                F[b] = res.f[sub_ptr[i]:sub_ptr[i + 1]]
                its[b] += res.iterations[i]
                if final_level:
                    final[b] = (res, i)
            secs += res.seconds
    return _assemble(graphs, pt, torch.cat([F[b][:, :k] for b in range(len(graphs))]), its[:, :k],
                     torch.stack([final[b][0].converged[final[b][1], :k] for b in range(len(graphs))]), secs[:k],
                     [h for b in range(len(graphs)) for h in final[b][0].histories[:k - 1]])


def incremental_eigenpairs(graphs: Graphs, p, k: int, params: SpectralParams | dict | str | None = None,
                           progress: bool = False, starts: list[Tensor] | None = None) -> EigenResult:
    """The first ``k`` p-eigenpairs of every graph by the incremental scheme (M-PGD or M-ADMM)
    from Gaussian (or given) starts.

    Args:
        graphs: B connected graphs.
        p: one exponent or ``(B,)`` per graph, in ``(1, 2]`` (M-PGD also accepts ``p > 2``,
            experimental, spec §8.1). Several ``p`` on one graph: ``graphs.repeat(n)``.
        k: number of eigenpairs including the constant ``f^(1)``.
        params: :class:`SpectralParams`, a preset name, a mapping, a YAML file or ``None`` (defaults);
            for :func:`p_eigenpairs` keyword ``overrides`` replace single fields (``method="pgd"``).
        progress: tqdm bar per eigenvector.
        starts: optional ``k - 1`` packed ``(N,)`` starts (default: Gaussian from ``params.seed + j``);
            an entry may be a list of candidate starts, run side by side, of which each graph
            keeps the one of lowest ``R_p`` (its iterations are reported).

    Returns:
        :class:`EigenResult`.

    Raises:
        InputError: ``k < 1``, ``p`` out of range, a disconnected or single-vertex graph.
    """
    prm = load_params(params)
    pt = check_exponent(graphs, p)
    if prm.method == "admm" and bool((pt > 2).any()):
        raise InputError(f"M-ADMM needs p in (1, 2] (the prox of spec §4.5); got {pt.tolist()}; use method='pgd'")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise InputError(f"k must be an int >= 1, got {k!r}")
    counts = graphs.num_verts_per_graph
    if bool((counts < k).any()):
        raise InputError(f"k = {k} eigenpairs need at least {k} vertices per graph; counts {counts.tolist()}")
    comps = graphs.components()
    if bool((comps != 1).any()):
        bad = torch.nonzero(comps != 1).flatten().tolist()
        raise InputError(f"graphs {bad} are not connected ({comps[bad].tolist()} components); the incremental "
                         "scheme starts from the constant of a connected graph")
    if starts is not None and len(starts) != k - 1:
        raise InputError(f"starts must hold k - 1 = {k - 1} vectors, got {len(starts)}")
    B, vb, dtype = len(graphs), graphs.vertex_batch, graphs.dtype
    pv = pt[vb]
    ones = torch.ones(graphs.n_verts, dtype=dtype, device=graphs.device)
    basis = append_orthonormal(ones[:, None][:, :0], ones, vb, B)
    F = [p_normalize(graphs, ones, pt)]
    iters = [torch.zeros(B, dtype=torch.long)]
    conv = [torch.ones(B, dtype=torch.bool)]
    seconds, histories = [0.0], []
    for j in range(1, k):
        t0 = starts[j - 1] if starts is not None else random_start(graphs, prm.seed + j)
        tic = time.perf_counter()
        t, n_it, ok, hist = _best_of(graphs, pt, basis, t0 if isinstance(t0, list) else [t0], prm, progress)
        seconds.append(time.perf_counter() - tic)
        F.append(p_normalize(graphs, psi_inv(t, pv), pt))
        basis = append_orthonormal(basis, t, vb, B)
        iters.append(n_it)
        conv.append(ok)
        histories.append(hist)
    return _assemble(graphs, pt, torch.stack(F, 1), torch.stack(iters, 1), torch.stack(conv, 1),
                     torch.tensor(seconds), histories)


def _best_of(graphs: Graphs, p: Tensor, basis: Tensor, t0s: list[Tensor], prm: SpectralParams,
             progress: bool) -> tuple[Tensor, Tensor, Tensor, object]:
    """One scheme run from each of the ``S`` packed starts ``t0s`` (side by side, as ``S`` copies
    of the union); per graph the result of lowest ``R~_p``: ``t`` ``(N,)``, its iterations and
    convergence ``(B,)`` and the run's history."""
    S, B, N = len(t0s), len(graphs), graphs.n_verts
    union = graphs if S == 1 else cat_graphs([graphs] * S)
    out = run(_scheme(union, p.repeat(S), basis.repeat(S, 1), torch.cat(t0s).to(graphs.dtype), prm),
              max_iter=prm.max_iter, tol=prm.tol, progress=progress)
    if S == 1:
        return out.state["t"], out.iterations, out.converged, out.history
    t = out.state["t"].reshape(S, N)
    R = transformed_rayleigh_quotient(union, out.state["t"], p.repeat(S)).reshape(S, B)
    pick = R.argmin(0)
    rows = pick[graphs.vertex_batch]
    return (t.gather(0, rows[None])[0], out.iterations.reshape(S, B).gather(0, pick[None])[0],
            out.converged.reshape(S, B).gather(0, pick[None])[0], out.history)


def _assemble(graphs: Graphs, p: Tensor, F: Tensor, iterations: Tensor, converged: Tensor, seconds: Tensor,
              histories: list) -> EigenResult:
    """:class:`EigenResult` of the eigenvectors ``F`` ``(N, K)``: estimates and pOrth."""
    K = F.shape[1]
    fits = [ols_eigenvalue(graphs, F[:, i], p) for i in range(K)]
    return EigenResult(f=F, p=p, lam_rp=torch.stack([p_rayleigh_quotient(graphs, F[:, i], p) for i in range(K)], 1),
                       lam_ols=torch.stack([a for a, _ in fits], 1), rmsr=torch.stack([b for _, b in fits], 1),
                       porth=p_orthogonality(graphs, F, p), iterations=iterations, converged=converged,
                       seconds=seconds, histories=histories)

