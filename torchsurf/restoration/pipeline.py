"""Restoration runs: scale normalisation around the ADMM, and the denoising entry point.

Each mesh is centred at its vertex centroid and scaled to a unit mean edge length (of its
initial vertices) before the solve, and mapped back afterwards, so parameters are scale-free.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..loop import RunResult, run
from ..ops.geometry import mean_edge_length
from ..structures.meshes import Meshes, check_meshes
from ..structures.reorder import REORDER_MIN_VERTS
from .admm import Problem, RestorationScheme
from .locality import SolverOrder
from .params import RestorationParams, load_params


@dataclass(frozen=True)
class RestorationResult:
    """Output of :func:`restore`.

    Attributes:
        meshes: restored batch (same topology as the input), original units.
        run: the loop's :class:`~torchsurf.loop.RunResult` (history of ``J`` and residuals,
            in normalised units; final state, stop reason).
        sharp_edges: (E_int,) bool final ``M_E`` on the interior edges.
        edge_batch: (E_int,) mesh of each interior edge.
        params: the parameters of each mesh.
    """

    meshes: Meshes
    run: RunResult
    sharp_edges: torch.Tensor
    params: list[RestorationParams]
    edge_batch: torch.Tensor

    @property
    def iterations(self) -> torch.Tensor:
        """(B,) ADMM iterations done per mesh."""
        return self.run.iterations

    def report(self) -> dict:
        """JSON-ready summary: per mesh iterations, final energy, primal residuals and the
        energy / relative-change history (normalised units), plus the stop reason and time."""
        hist, state = self.run.history, self.run.state
        energies = hist.energies
        return {
            "stop_reason": self.run.stop_reason,
            "seconds": self.run.elapsed,
            "meshes": [{
                "iterations": int(self.run.iterations[b]),
                "converged": bool(self.run.converged[b]),
                "energy_initial": float(hist.initial_energies[b]),
                "energy": energies[:, b][~energies[:, b].isnan()].tolist(),  # NaN: the mesh had frozen
                "relative_change": hist.residuals[:, b][~hist.residuals[:, b].isnan()].tolist(),
                "primal_residual_t": float(state["res_t"][b]),
                "primal_residual_n": float(state["res_n"][b]),
                "sharp_edges": int(self.sharp_edges[self.edge_batch == b].sum()),
            } for b in range(len(self.meshes))],
        }


def _params_per_mesh(params, n: int) -> list[RestorationParams]:
    if isinstance(params, (list, tuple)):
        if len(params) != n:
            raise InputError(f"got {len(params)} parameter sets for a batch of {n} meshes")
        return [load_params(p) for p in params]
    return [load_params(params)] * n


def _checked_rows(x, rows: int, cols: int | None, like: torch.Tensor, name: str) -> torch.Tensor:
    x = torch.as_tensor(x, device=like.device)
    shape = (rows,) if cols is None else (rows, cols)
    if tuple(x.shape) != shape:
        raise InputError(f"{name} must have shape {shape}, got {tuple(x.shape)}")
    if x.is_floating_point() and not bool(torch.isfinite(x).all()):
        raise InputError(f"{name} has NaN or infinite entries")
    return x


def _checked_lam(lam, n: int, like: torch.Tensor) -> torch.Tensor:
    """(B,) per-mesh fidelity weights from a number or a (B,) tensor, keeping autograd."""
    lam = torch.as_tensor(lam, device=like.device).to(like.dtype)
    if lam.dim() == 0:
        lam = lam.expand(n)
    if tuple(lam.shape) != (n,):
        raise InputError(f"lam must be one number or one per mesh ({n},), got shape {tuple(lam.shape)}")
    if not bool(torch.isfinite(lam).all()) or bool((lam < 0).any()):
        raise InputError(f"lam must be finite and >= 0, got {lam.detach().tolist()}")
    return lam


def restore(meshes: Meshes, params: RestorationParams | str | Sequence = None, *, target=None,
            vertex_mask=None, edge_lock=None, lam=None, differentiable: bool = False, progress: bool = False,
            callbacks=(), time_budget=None, reorder: bool | None = None) -> RestorationResult:
    """Minimise the restoration energy (thesis eq. 2.4) by ADMM, one problem per mesh of the batch.

    Args:
        meshes: batch; its vertices are the initial iterate ``V^(0)`` (float64 advised).
        params: one :class:`RestorationParams`, preset name or YAML path for all meshes, or a
            sequence with one per mesh (default: preset ``"denoise-gaussian"``).
        target: (V, 3) fidelity target ``V_0`` (default: the input vertices).
        vertex_mask: (V,) fidelity mask ``M_V`` in [0, 1] (default 1: pure denoising).
        edge_lock: (E,) integers over ``meshes.topology.edges``: -1 free (sharp-edge test), 0
            forced smooth (e.g. inside holes), 1 forced sharp (default: all free).
        lam: fidelity weight replacing ``params.lam``: a number or a (B,) tensor, one per mesh
            (normalised units; may require grad).
        differentiable: keep autograd through the normalisation and every iteration, so the
            result's vertices can be back-propagated to the input vertices, ``target`` and
            ``lam`` (see :mod:`torchsurf.restoration.admm`; needs ``n_solver="direct"``).
        progress: tqdm bar; callbacks, time_budget: passed to :func:`torchsurf.loop.run`.
        reorder: solve with the vertices and faces of the meshes renumbered for locality
            (:meth:`Meshes.reordered`): ``None`` (default) the meshes of at least
            ``REORDER_MIN_VERTS`` vertices, ``True`` every mesh, ``False`` none. The result
            (meshes, sharp edges, the run's final state) is in the input's order either way; the
            two orders give the same iterates up to rounding (sums run in another order), and a
            mesh gets the same bits in a batch as alone. Callbacks see the solver's order.

    Returns:
        :class:`RestorationResult`.
    """
    check_meshes(meshes, "restore")
    plist = _params_per_mesh(params, len(meshes))
    v = meshes.verts_packed()
    v = v if differentiable else v.detach()
    target = v if target is None else _checked_rows(target, v.shape[0], 3, v, "target").to(v.dtype)
    mask = (torch.ones_like(v[:, 0]) if vertex_mask is None
            else _checked_rows(vertex_mask, v.shape[0], None, v, "vertex_mask").to(v.dtype))
    if bool(((mask < 0) | (mask > 1)).any()):
        raise InputError("vertex_mask entries must lie in [0, 1]")
    n_edges = meshes.topology.n_edges
    lock = (torch.full((n_edges,), -1, dtype=torch.long, device=v.device) if edge_lock is None
            else _checked_rows(edge_lock, n_edges, None, v, "edge_lock").long())
    if bool(((lock < -1) | (lock > 1)).any()):
        raise InputError("edge_lock entries must be -1 (free), 0 (smooth) or 1 (sharp)")

    if reorder is not None and not isinstance(reorder, bool):
        raise InputError(f"reorder must be None, True or False, got {reorder!r}")
    min_verts = {None: REORDER_MIN_VERTS, True: 0, False: None}[reorder]
    big = min_verts is not None and int(meshes.num_verts_per_mesh().max()) >= min_verts
    order = SolverOrder(meshes, min_verts) if big else None
    if order is not None:
        meshes, v, target, mask, lock = order.to_solver(v, target, mask, lock)
    vb, n = meshes.vertex_batch, len(meshes)
    counts = meshes.num_verts_per_mesh().to(v.dtype)
    center = v.new_zeros(n, 3).index_add_(0, vb, v) / counts[:, None]
    scale = mean_edge_length(v, meshes.topology, meshes.edge_batch, n)
    if bool((scale <= 0).any()):
        raise InputError("a mesh has zero mean edge length; nothing to restore")
    normal = (v - center[vb]) / scale[vb, None]
    problem = Problem(meshes.with_verts(normal), (target - center[vb]) / scale[vb, None], mask, lock)
    lam = None if lam is None else _checked_lam(lam, n, v)
    scheme = RestorationScheme(problem, plist, lam=lam, differentiable=differentiable)
    result = run(scheme, max_iter=plist[0].max_iter, tol=plist[0].tol, progress=progress,
                 callbacks=callbacks, time_budget=time_budget, grad=differentiable)
    out = result.state["verts"] * scale[vb, None] + center[vb]
    sharp, edge_batch = result.state["sharp"], scheme.eb
    if order is not None:
        result, out, edge_batch = order.to_input(result, out, edge_batch)
        sharp, meshes = result.state["sharp"], order.meshes
    return RestorationResult(meshes.with_verts(out), result, sharp, plist, edge_batch)


def denoise(meshes: Meshes, params: RestorationParams | str | Sequence = "denoise-gaussian", **kwargs
            ) -> RestorationResult:
    """Feature-aware denoising (spec §3): ``M_V = 1``, ``M_E`` from the noisy input; see :func:`restore`."""
    return restore(meshes, params, **kwargs)
