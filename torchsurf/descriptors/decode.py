"""Decoders of the linear descriptors: LAP (one solve, spec §6.1) and NCC (normal update, §6.2).

Both minimise ``1/2 |(A V - delta)_R|^2 + mu/2 |S V - v̄|^2`` (penalty convention in
:mod:`torchsurf.descriptors.constraints`) with the fixed vertices eliminated; ``R`` drops the
rows of fixed vertices (``boundary_rows="drop"``, the square Dirichlet problem). A batch is one
block-diagonal system, so every mesh gets the result of its own call.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError
from ..loop import RunResult, Scheme, item_norm, run
from ..ops.geometry import vertex_normals
from ..structures.meshes import Meshes, check_meshes
from .constraints import SoftConstraints, check_anchored, check_dirichlet
from .laplacian_coords import LaplacianCoordinates
from .linear import LinearDecoder
from .ncc import NormalControlledCoordinates

#: ``eps`` added to both denominators of the stop rule (3.28) (a flat texture has ``E -> 0``).
STOP_EPS = 1e-12
BOUNDARY_ROWS = ("drop", "keep")


@dataclass
class DecodeResult:
    """Outcome of a decode.

    Attributes:
        verts: (V, 3) decoded packed positions (fixed rows equal ``fixed_positions``).
        iterations: (B,) long iterations per mesh (0 for the direct LAP solve).
        run: the :class:`~torchsurf.loop.RunResult` of iterative decodes (state, history,
            convergence), ``None`` for LAP.
        energies: (k + 1, B) float64 energy history: row 0 the initial iterate, row ``t``
            after iteration ``t`` (NaN once a mesh has converged); LAP: one row, the solution.
        descriptor_energy: (B,) ``1/2 |descriptor residual|^2`` at ``verts``.
        penalty: (B,) ``mu/2 |S V - v̄|^2`` at ``verts``.
        mu: the penalty weight used (spec §4.2 convention).
    """

    verts: torch.Tensor
    iterations: torch.Tensor
    run: RunResult | None
    energies: torch.Tensor
    descriptor_energy: torch.Tensor
    penalty: torch.Tensor
    mu: float


def stop_measure(verts: torch.Tensor, prev: torch.Tensor, energy: torch.Tensor, prev_energy: torch.Tensor,
                 vertex_batch: torch.Tensor, n_meshes: int) -> torch.Tensor:
    """(B,) stop rule (3.28): ``min(|V_k - V_k-1| / (|V_k| + eps), |E_k - E_k-1| / (|E_k| + eps))``.

    A mesh stops when either relative change falls below ``tol``.
    """
    dv = item_norm(verts - prev, vertex_batch, n_meshes) / (item_norm(verts, vertex_batch, n_meshes) + STOP_EPS)
    de = (energy - prev_energy).abs() / (energy.abs() + STOP_EPS)
    return torch.minimum(dv, de.to(dv))


def energy_history(result: RunResult) -> torch.Tensor:
    """(k + 1, B) initial energies stacked on the per-iteration ones of a run."""
    h = result.history
    return torch.cat([h.initial_energies[None], h.energies])


def _rows(fixed: torch.Tensor, boundary_rows: str, where: str) -> torch.Tensor:
    if boundary_rows not in BOUNDARY_ROWS:
        raise InputError(f"{where}: boundary_rows must be one of {BOUNDARY_ROWS}, got {boundary_rows!r}")
    return ~fixed if boundary_rows == "drop" else torch.ones_like(fixed)


def _check_operator(coords, kind, meshes: Meshes, where: str) -> None:
    if not isinstance(coords, kind):
        raise InputError(f"{where} takes {kind.__name__}, got {type(coords).__name__}")
    n = meshes.verts_packed().shape[0]
    if coords.operator.shape != (n, n):
        raise InputError(f"{where}: the coordinates encode {coords.operator.shape[0]} vertices, the batch has {n}")


def decode_laplacian(coords: LaplacianCoordinates, meshes: Meshes, fixed: torch.Tensor, fixed_positions: torch.Tensor,
                     constraints: SoftConstraints | None = None, boundary_rows: str = "drop") -> DecodeResult:
    """GTT-LAP / (1.29): ``argmin 1/2 |(L_w V - delta_L)_R|^2 + mu/2 |S V - v̄|^2``, ``V_B`` fixed.

    Args:
        coords: :func:`~torchsurf.descriptors.laplacian_coordinates` of the source.
        meshes: the batch to decode (its topology must be the source's; positions unused).
        fixed: (V,) bool Dirichlet vertices; fixed_positions: (V, 3) (rows used where fixed).
        constraints: optional soft constraints.
        boundary_rows: ``"drop"`` the rows of fixed vertices (default) or ``"keep"`` them as
            extra least-squares equations (spec §6.1, A2).

    Raises:
        InputError: mismatched shapes or options. SolverError: a component without anchor.
    """
    where = "decode_laplacian"
    check_meshes(meshes, where)
    _check_operator(coords, LaplacianCoordinates, meshes, where)
    fixed, fixed_positions, cons = check_dirichlet(meshes, fixed, fixed_positions, constraints, where)
    rows = _rows(fixed, boundary_rows, where)
    check_anchored(meshes, fixed, fixed_positions, cons, where)
    decoder = LinearDecoder(coords.operator, rows, fixed, fixed_positions, cons)
    verts = decoder.solve(coords.delta)
    fid, pen = decoder.terms(verts, coords.delta, meshes.vertex_batch, len(meshes))
    zeros = torch.zeros(len(meshes), dtype=torch.long)
    return DecodeResult(verts, zeros, None, (fid + pen).detach().cpu()[None].double(), fid, pen, cons.mu)


class NCCScheme(Scheme):
    """The NCC fixed point (3.18)-(3.19): solve with ``delta^(k)``, then ``delta^(k+1)_i = h_i n_i(V^(k+1))``.

    State (packed over the batch): ``verts`` (V, 3); ``delta`` (V, 3) the right-hand side of
    the next solve (``delta_N`` at first; the update touches interior rows only, since
    ``delta_N`` is not normal on open fans); ``energy`` (B,) ``1/2 |(N_w V - delta(V))_R|^2``
    plus the penalty, with ``delta(V)`` the update evaluated at ``V``.
    """

    main_key = "verts"

    def __init__(self, coords: NormalControlledCoordinates, meshes: Meshes, decoder: LinearDecoder,
                 init: torch.Tensor):
        self.coords, self.meshes, self.decoder, self.init_verts = coords, meshes, decoder, init
        self.n_items = len(meshes)
        self.vb = meshes.vertex_batch

    def item_index(self):
        return {"verts": self.vb, "delta": self.vb}

    def updated_delta(self, verts: torch.Tensor) -> torch.Tensor:
        """(V, 3) ``h_i n_i(V)`` on interior rows, ``delta_N`` elsewhere (area-weighted normals)."""
        c = self.coords
        n = vertex_normals(verts, self.meshes.faces_packed(), "area")
        return torch.where(c.interior[:, None], c.signature[:, None] * n, c.delta)

    def energy(self, verts: torch.Tensor) -> torch.Tensor:
        fid, pen = self.decoder.terms(verts, self.updated_delta(verts), self.vb, self.n_items)
        return fid + pen

    def init(self):
        v = self.init_verts
        return {"verts": v, "delta": self.coords.delta.clone(), "energy": self.energy(v)}

    def step(self, state, active):
        v = self.decoder.solve(state["delta"])
        return {"verts": v, "delta": self.updated_delta(v), "energy": self.energy(v)}

    def residuals(self, state, prev):
        return stop_measure(state["verts"], prev["verts"], state["energy"], prev["energy"], self.vb, self.n_items)

    def energies(self, state):
        return state["energy"]


def decode_ncc(coords: NormalControlledCoordinates, meshes: Meshes, fixed: torch.Tensor, fixed_positions: torch.Tensor,
               constraints: SoftConstraints | None = None, max_iter: int = 50, tol: float = 1e-4,
               progress: bool = False) -> DecodeResult:
    """GTT-NCC (3.18)-(3.19): factor ``N_RF^T N_RF + mu S^T S`` once, then alternate solves and
    normal updates ``delta_i = h_i n_i(V)`` until the stop rule (3.28) (``tol``) or ``max_iter``.

    ``n_i(V)`` are the area-weighted vertex normals of the iterate, ``h`` the source's signature
    (so the sign follows the source normal, spec §6.2 [R]); only interior rows are updated.
    Rows of fixed vertices are dropped. Arguments as :func:`decode_laplacian`; the initial
    iterate (for the first energy and stop test) is the batch's vertices with fixed rows set.
    Runs through :func:`torchsurf.loop.run`; ``progress`` shows its bar.
    """
    where = "decode_ncc"
    check_meshes(meshes, where)
    _check_operator(coords, NormalControlledCoordinates, meshes, where)
    fixed, fixed_positions, cons = check_dirichlet(meshes, fixed, fixed_positions, constraints, where)
    check_anchored(meshes, fixed, fixed_positions, cons, where)
    decoder = LinearDecoder(coords.operator, ~fixed, fixed, fixed_positions, cons)
    init = torch.where(fixed[:, None], fixed_positions, meshes.verts_packed().detach())
    scheme = NCCScheme(coords, meshes, decoder, init)
    result = run(scheme, max_iter=max_iter, tol=tol, progress=progress)
    verts = result.state["verts"]
    fid, pen = decoder.terms(verts, scheme.updated_delta(verts), scheme.vb, len(meshes))
    return DecodeResult(verts, result.iterations, result, energy_history(result), fid, pen, cons.mu)
