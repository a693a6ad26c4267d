"""Restoration runs: scale normalisation around the ADMM, and the denoising entry point.

Each mesh is centred at its vertex centroid and scaled to a unit mean edge length (of its
initial vertices) before the solve, and mapped back afterwards, so parameters are scale-free.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..loop import RunResult, run
from ..ops.geometry import face_normals, mean_edge_length
from ..structures.meshes import Meshes, check_meshes
from ..structures.reorder import REORDER_MIN_VERTS
from .admm import Problem, RestorationScheme
from .baselines import taubin_smoothing
from .guidance import feature_gate, folded_fraction
from .locality import SolverOrder
from .noise import NOISE_SMOOTHING, noise_level_from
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
        noise_level: (B,) the input's estimated noise level (:func:`estimate_noise_level`,
            mean edge lengths).
        folded: (B, 2) share of faces folded against the input's smoothed normals, in the input
            and in the solver's result (the safeguard's measure; NaN where it is off).
        fell_back: (B,) bool, the safeguard kept the input (``meshes`` holds it for those meshes).
    """

    meshes: Meshes
    run: RunResult
    sharp_edges: torch.Tensor
    params: list[RestorationParams]
    edge_batch: torch.Tensor
    noise_level: torch.Tensor
    folded: torch.Tensor
    fell_back: torch.Tensor

    @property
    def iterations(self) -> torch.Tensor:
        """(B,) ADMM iterations done per mesh."""
        return self.run.iterations

    def report(self) -> dict:
        """JSON-ready summary: per mesh whether it converged, iterations, the estimated noise
        level, the parameters used, the safeguard's verdict, final energy, primal residuals and
        the energy and stop-rule residual history (normalised units), plus the stop reason and time."""
        hist, state = self.run.history, self.run.state
        energies = hist.energies
        return {
            "stop_reason": self.run.stop_reason,
            "seconds": self.run.elapsed,
            "meshes": [{
                "iterations": int(self.run.iterations[b]),
                "converged": bool(self.run.converged[b]),
                "noise_level": float(self.noise_level[b]),
                "params": dataclasses.asdict(self.params[b]),
                "safeguard": {"folded_input": _finite_or_none(self.folded[b, 0]),
                              "folded_result": _finite_or_none(self.folded[b, 1]),
                              "kept_input": bool(self.fell_back[b])},
                "energy_initial": float(hist.initial_energies[b]),
                "energy": energies[:, b][~energies[:, b].isnan()].tolist(),  # NaN: the mesh had frozen
                "residual": hist.residuals[:, b][~hist.residuals[:, b].isnan()].tolist(),  # of the stop rule
                "primal_residual_t": float(state["res_t"][b]),
                "primal_residual_n": float(state["res_n"][b]),
                "sharp_edges": int(self.sharp_edges[self.edge_batch == b].sum()),
            } for b in range(len(self.meshes))],
        }


def _finite_or_none(x: torch.Tensor) -> float | None:
    return float(x) if bool(torch.isfinite(x)) else None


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

    The input's noise level is estimated (:func:`estimate_noise_level`) for the report; the
    parameters' ``feature_guidance`` takes ``M_E`` on the free edges from a guidance field and
    their ``safeguard`` may keep a mesh's input (see :class:`RestorationParams`).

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

    with torch.no_grad():
        smooth = taubin_smoothing(meshes, NOISE_SMOOTHING)
        noise = noise_level_from(meshes, smooth)
        lock = _guided_lock(meshes, lock, plist)
    inputs = meshes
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
        sharp = result.state["sharp"]
    out, folded, fell_back = _safeguard(inputs, smooth, out, result, plist)
    return RestorationResult(inputs.with_verts(out), result, sharp, plist, edge_batch, noise, folded, fell_back)


def _guided_lock(meshes: Meshes, lock: torch.Tensor, plist: list[RestorationParams]) -> torch.Tensor:
    """``lock`` (E,) with ``M_E`` from the guidance field (:func:`feature_gate`) on the free
    edges of the meshes whose parameters ask for it."""
    eb = meshes.edge_batch
    guided = torch.tensor([p.feature_guidance for p in plist], device=lock.device)[eb]
    if not bool(guided.any()):
        return lock
    dtype = meshes.verts_packed().dtype
    threshold = torch.tensor([p.threshold * p.guidance_ratio for p in plist], dtype=dtype, device=lock.device)
    rings = torch.tensor([p.guidance_rings for p in plist], device=lock.device)
    gate = torch.zeros_like(guided)
    for r in sorted({p.guidance_rings for p in plist if p.feature_guidance}):  # one value, as a rule
        gate |= (rings[eb] == r) & feature_gate(meshes, threshold[eb], rings=r)
    return torch.where((lock < 0) & guided, gate.long(), lock)


def _safeguard(meshes: Meshes, smooth: torch.Tensor, out: torch.Tensor, result: RunResult,
               plist: list[RestorationParams]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The input instead of the result for the meshes whose result folds more faces than the
    input (against the smoothed input's normals, beyond ``fold_margin``) or raised ``J``.

    Returns the vertices (V, 3), the folded shares (B, 2) (NaN where the safeguard is off) and
    the (B,) bool fallback flags."""
    n, v = len(meshes), meshes.verts_packed()
    on = torch.tensor([p.safeguard for p in plist], device=v.device)
    folded = v.new_full((n, 2), float("nan"))
    if not bool(on.any()):
        return out, folded, torch.zeros_like(on)
    with torch.no_grad():
        faces, fb = meshes.faces_packed(), meshes.face_batch
        reference = face_normals(smooth, faces)
        folded = torch.stack([folded_fraction(v.detach(), faces, reference, fb, n),
                              folded_fraction(out.detach(), faces, reference, fb, n)], 1)
        margin = torch.tensor([p.fold_margin for p in plist], dtype=v.dtype, device=v.device)
        rose = result.state["energy"].detach() > result.history.initial_energies.to(v.device)
        fell_back = on & ((folded[:, 1] > folded[:, 0] + margin) | rose)
        folded = torch.where(on[:, None], folded, float("nan"))
    return torch.where(fell_back[meshes.vertex_batch, None], v, out), folded, fell_back


def denoise(meshes: Meshes, params: RestorationParams | str | Sequence = "denoise-gaussian", **kwargs
            ) -> RestorationResult:
    """Feature-aware denoising (spec §3): ``M_V = 1``, ``M_E`` from the noisy input; see :func:`restore`."""
    return restore(meshes, params, **kwargs)
