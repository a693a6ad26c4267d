"""Soft positional constraints and the Dirichlet / anchoring checks of the decoders.

Penalty convention (spec ch. 3 §4.2, [D]): every decoder minimises

    E(V) = 1/2 |descriptor residual|^2 + mu/2 |S V - targets|_F^2,

with ``S`` the 0/1 selection of the constrained vertices. The thesis' ``lambda`` maps to
``mu = lambda^2`` for GTT-LAP/NCC ((3.17)-(3.18): stacked rows ``[L_w; lambda S]``) and to
``mu = 2 lambda`` for GTT-MVE ((3.21)/(GN)); :meth:`SoftConstraints.from_lambda` applies it.
Results report ``mu``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..errors import InputError, SolverError, format_indices
from ..ops.geometry import rowdot
from ..structures.meshes import Meshes

#: ``model -> mu(lambda)`` of the thesis' three penalty normalisations (spec §4.2).
THESIS_MU = {"lap": lambda lam: lam ** 2, "ncc": lambda lam: lam ** 2, "mve": lambda lam: 2 * lam}


@dataclass(frozen=True)
class SoftConstraints:
    """The penalty ``mu/2 |S V - targets|^2`` on ``m`` vertices of a packed batch.

    Attributes:
        index: (m,) long packed vertex ids (repeats add up; on fixed vertices the term is a
            constant and is ignored by the solves).
        targets: (m, 3) target positions ``v̄``.
        mu: penalty weight ``>= 0`` in the canonical form above.
    """

    index: torch.Tensor
    targets: torch.Tensor
    mu: float

    @classmethod
    def from_lambda(cls, index: torch.Tensor, targets: torch.Tensor, lam: float, model: str) -> SoftConstraints:
        """Constraints with the thesis' ``lambda`` of ``model`` (``"lap"``, ``"ncc"``, ``"mve"``):
        ``mu = lambda^2`` for LAP/NCC, ``mu = 2 lambda`` for MVE (defaults 10 -> 100, 1 -> 2)."""
        if model not in THESIS_MU:
            raise InputError(f"SoftConstraints.from_lambda: model must be one of {sorted(THESIS_MU)}, got {model!r}")
        return cls(index, targets, float(THESIS_MU[model](lam)))

    def checked(self, verts: torch.Tensor, where: str) -> SoftConstraints:
        """Validated copy for a batch with packed vertices ``verts`` (V, 3): long ``index`` in
        range, ``targets`` (m, 3) cast to the vertices' dtype and device, finite ``mu >= 0``."""
        idx, t = self.index, self.targets
        if not isinstance(idx, torch.Tensor) or idx.dim() != 1 or idx.dtype.is_floating_point or idx.dtype == torch.bool:
            raise InputError(f"{where}: constraints.index must be a 1-D integer tensor of vertex ids")
        if not isinstance(t, torch.Tensor) or t.shape != (idx.shape[0], 3):
            raise InputError(f"{where}: constraints.targets must have shape ({idx.shape[0]}, 3), got "
                             f"{tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__}")
        if idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= verts.shape[0]):
            raise InputError(f"{where}: constraints.index has vertex ids outside [0, {verts.shape[0]})")
        mu = self.mu
        if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not math.isfinite(mu) or mu < 0:
            raise InputError(f"{where}: constraints.mu must be a finite number >= 0, got {mu!r}")
        t = t.to(verts)
        if not bool(torch.isfinite(t).all()):
            raise InputError(f"{where}: constraints.targets has non-finite entries")
        return SoftConstraints(idx.to(device=verts.device, dtype=torch.long), t, float(mu))

    def diagonal(self, n_verts: int, like: torch.Tensor) -> torch.Tensor:
        """(V,) diagonal of ``mu S^T S`` (``mu`` times the number of constraints per vertex)."""
        return like.new_zeros(n_verts).index_add_(0, self.index, like.new_full(self.index.shape, self.mu))

    def rhs(self, n_verts: int) -> torch.Tensor:
        """(V, 3) ``mu S^T targets``."""
        return self.targets.new_zeros(n_verts, 3).index_add_(0, self.index, self.mu * self.targets)

    def gradient(self, verts: torch.Tensor) -> torch.Tensor:
        """(V, 3) ``mu S^T (S V - targets)``."""
        return torch.zeros_like(verts).index_add_(0, self.index, self.mu * (verts[self.index] - self.targets))

    def penalty(self, verts: torch.Tensor, vertex_batch: torch.Tensor, n_meshes: int) -> torch.Tensor:
        """(B,) ``mu/2 |S V - targets|^2`` per mesh."""
        d = verts[self.index] - self.targets
        return verts.new_zeros(n_meshes).index_add_(0, vertex_batch[self.index], 0.5 * self.mu * rowdot(d, d))


def no_constraints(verts: torch.Tensor) -> SoftConstraints:
    """An empty constraint set (``mu = 0``) for ``verts``' dtype and device."""
    return SoftConstraints(torch.zeros(0, dtype=torch.long, device=verts.device), verts.new_zeros(0, 3), 0.0)


def check_dirichlet(meshes: Meshes, fixed, fixed_positions, constraints: SoftConstraints | None, where: str
                    ) -> tuple[torch.Tensor, torch.Tensor, SoftConstraints]:
    """Validate the Dirichlet data of a decode.

    Args:
        fixed: (V,) bool mask of Dirichlet vertices; fixed_positions: (V, 3), read where fixed.

    Returns:
        fixed (V,) bool, fixed_positions (V, 3) in the batch's dtype and device, and the
        checked constraints (an empty set when ``None``).
    """
    v = meshes.verts_packed()
    if not isinstance(fixed, torch.Tensor) or fixed.dtype != torch.bool or fixed.shape != (v.shape[0],):
        raise InputError(f"{where}: fixed must be a ({v.shape[0]},) bool mask, got "
                         f"{(tuple(fixed.shape), fixed.dtype) if isinstance(fixed, torch.Tensor) else type(fixed).__name__}")
    if not isinstance(fixed_positions, torch.Tensor) or fixed_positions.shape != v.shape:
        raise InputError(f"{where}: fixed_positions must have shape {tuple(v.shape)}, got "
                         f"{tuple(fixed_positions.shape) if isinstance(fixed_positions, torch.Tensor) else type(fixed_positions).__name__}")
    fixed = fixed.to(v.device)
    fixed_positions = fixed_positions.to(v)
    if not bool(torch.isfinite(fixed_positions[fixed]).all()):
        raise InputError(f"{where}: fixed_positions has non-finite entries on fixed vertices")
    if constraints is not None and not isinstance(constraints, SoftConstraints):
        raise InputError(f"{where}: constraints must be SoftConstraints or None, got {type(constraints).__name__}")
    cons = no_constraints(v) if constraints is None else constraints.checked(v, where)
    return fixed, fixed_positions, cons


def check_anchored(meshes: Meshes, fixed: torch.Tensor, fixed_positions: torch.Tensor, cons: SoftConstraints,
                   where: str, non_collinear: bool = False) -> None:
    """Raise :class:`SolverError` unless every connected component is anchored.

    A component is anchored by its fixed vertices and (when ``mu > 0``) its constrained ones:
    at least one for the linear decoders (``L_w`` and ``N_w`` have rank ``V - K``), and at
    least three non-collinear points for MVE (``non_collinear``), whose residual vanishes on
    every similarity image of a solution.
    """
    topo, v = meshes.topology, meshes.verts_packed()
    comp = topo.components
    n_comp = topo.n_components
    anchor_pos = fixed_positions[fixed]
    anchor_comp = comp[fixed]
    if cons.mu > 0 and cons.index.numel():
        anchor_pos = torch.cat([anchor_pos, cons.targets])
        anchor_comp = torch.cat([anchor_comp, comp[cons.index]])
    count = torch.bincount(anchor_comp, minlength=n_comp)
    bad = count == 0
    need = "a fixed or soft-constrained vertex"
    if non_collinear:
        mean = v.new_zeros(n_comp, 3).index_add_(0, anchor_comp, anchor_pos) / count.clamp(min=1)[:, None]
        d = anchor_pos - mean[anchor_comp]
        cov = v.new_zeros(n_comp, 3, 3).index_add_(0, anchor_comp, d[:, :, None] * d[:, None, :])
        eig = torch.linalg.eigvalsh(cov)  # ascending
        bad = bad | (eig[:, 1] <= 1e-12 * eig[:, 2]) | (count < 3)
        need = ("3 non-collinear fixed or soft-constrained vertices (the zero set of the MVE residual is "
                "closed under similarities)")
    if bool(bad.any()):
        c = int(torch.nonzero(bad)[0, 0])
        members = torch.nonzero(comp == c).reshape(-1)
        mesh = int(meshes.vertex_batch[members[0]])
        first = int(comp[meshes.vertex_ptr[mesh]])
        extra = (" (an isolated vertex: drop it with meshes.drop_unreferenced())"
                 if members.numel() == 1 and not bool(topo.is_referenced[members[0]]) else "")
        raise SolverError(f"{where}: the system is singular: connected component {c - first} of mesh {mesh} "
                          f"(vertices {format_indices(members.tolist(), 5)}) has {int(count[c])} anchor(s), it "
                          f"needs {need}{extra}; {int(bad.sum())} component(s) in all")
