"""GTT-MVE decode (1.39)/(3.21): Gauss-Newton with Armijo backtracking (spec §6.3).

Minimises ``E(V) = 1/2 sum_{i interior, free} |v_i - F_i(V)|^2 + mu/2 |S V - v̄|^2`` over the
free vertices. Each iteration solves the SPD system
``(J^T J + mu S^T S) p = -(J^T r + mu S^T (S V - v̄))`` (free rows and columns of the chosen
Jacobian; one CHOLMOD factorization for the whole block-diagonal batch), then backtracks per
mesh from ``alpha = 1`` until ``E(V + alpha p) <= E(V) + c alpha p^T grad E(V)``, with the exact
gradient (the frozen-normal ``J^T r`` is only an approximation of it): in closed form
(:func:`~torchsurf.descriptors.mve.mve_residual_vjp`), by autograd for the exact Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError, format_indices
from ..linalg import SparseMatrix, add_diagonal, cg, factorize, gram
from ..loop import Scheme, item_sum, run
from ..ops.geometry import rowdot
from ..structures.meshes import Meshes, check_meshes
from .constraints import SoftConstraints, check_anchored, check_dirichlet
from .decode import DecodeResult, energy_history, stop_measure
from .mve import (
    JACOBIANS,
    MeanValueEncoding,
    RingTerms,
    free_jacobian_layout,
    free_ring_layout,
    frozen_normal_blocks,
    mve_residual,
    mve_residual_terms,
    mve_residual_vjp,
    mve_ring_jacobian,
)

#: Halvings of the step before a mesh's line search gives up for this iteration (step 0).
MAX_BACKTRACKS = 30
SHRINK = 0.5
#: How the Gauss-Newton system is solved: a fresh CHOLMOD factorization every iteration, or
#: conjugate gradients preconditioned by one factorization of the mean-value part of the
#: system (``(I - W)^T (I - W) + mu S^T S``, the Jacobian without its normal terms, one
#: coordinate's size): a few CG steps then replace each factorization.
GN_SOLVERS = ("direct", "pcg")
#: CG's relative residual: the thesis' stop tolerance. Tighter buys nothing at the outer rule's
#: accuracy: on the bench's 65,712 unknowns the iterates move 5e-5 from the direct solver's
#: (1e-6 at 1e-6), while both end 1.3e-3 from a 60-iteration run to tol 1e-9; d_H of Table 3.1 and
#: Fig. 3.7 agree to 4 digits. Each GN system then takes 4-6 CG steps instead of 6-9.
PCG_RTOL = 1e-4
PCG_MAXITER = 200


@dataclass(frozen=True)
class _Pass:
    """One evaluation at ``x``: residual (V, 3), energy (B,) and the ring terms of the
    frozen-normal Jacobian; for the exact Jacobian instead (``terms`` ``None``) ``x`` is a leaf
    and the energy carries its autograd graph."""

    x: torch.Tensor
    residual: torch.Tensor
    energy: torch.Tensor
    terms: RingTerms | None


class GaussNewtonScheme(Scheme):
    """Batched Gauss-Newton for MVE; all non-interior vertices are fixed.

    State (packed over the batch): ``verts`` (V, 3); ``energy`` (B,) ``E(V)``; ``alpha`` (B,)
    the accepted step of the last iteration (0: the line search found no decrease, the mesh
    keeps its vertices and stops by the rule (3.28)); ``steepest`` (B,) bool, the GN direction
    was not a descent direction and ``-grad E`` was used instead.
    """

    main_key = "verts"

    def __init__(self, enc: MeanValueEncoding, meshes: Meshes, fixed: torch.Tensor, cons: SoftConstraints,
                 init: torch.Tensor, jacobian: str, armijo_c: float, gn_solver: str = "pcg"):
        self.enc, self.cons, self.init_verts, self.jacobian, self.c = enc, cons, init, jacobian, armijo_c
        self.gn_solver, self.preconditioner = gn_solver, None
        self.carried: tuple[torch.Tensor, _Pass] | None = None  # the accepted trial's pass
        self.n_items, self.vb = len(meshes), meshes.vertex_batch
        self.free = ~fixed
        self.free_ids = torch.nonzero(self.free).reshape(-1)
        # J_FF's and J_FF^T's values are one gather each from the ring blocks (then the
        # identity block), on one symmetric pattern
        self.pattern, self.j_index, self.jt_index = free_jacobian_layout(enc, self.free, jacobian)
        self.penalty_diag = cons.diagonal(fixed.shape[0], init)[self.free].repeat_interleave(3)
        # per-mesh CG recurrences (one mesh: the plain, cheaper reductions)
        self.groups3 = self.vb[self.free_ids].repeat_interleave(3) if self.n_items > 1 else None

    def item_index(self):
        return {"verts": self.vb}

    def terms(self, verts: torch.Tensor, r: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,) ``1/2 |r_free|^2`` and (B,) penalty per mesh (differentiable); ``r``: the residual
        at ``verts`` when already computed."""
        r = mve_residual(verts, self.enc) if r is None else r
        fid = verts.new_zeros(self.n_items).index_add_(0, self.vb, 0.5 * rowdot(r, r) * self.free)
        return fid, self.cons.penalty(verts, self.vb, self.n_items)

    def energy(self, verts: torch.Tensor, r: torch.Tensor | None = None) -> torch.Tensor:
        fid, pen = self.terms(verts, r)
        return fid + pen

    def init(self):
        v = self.init_verts
        zeros = v.new_zeros(self.n_items)
        self.carried = (v, self.evaluate(v))  # the first step starts from this pass
        return {"verts": v, "energy": self.carried[1].energy.detach(), "alpha": zeros,
                "steepest": torch.zeros(self.n_items, dtype=torch.bool, device=v.device)}

    def evaluate(self, verts: torch.Tensor) -> _Pass:
        """The :class:`_Pass` at ``verts`` (one decoder pass over the rings); with its autograd
        graph for the exact Jacobian only, whose gradient autograd takes."""
        if self.jacobian == "exact":
            with torch.enable_grad():
                x = verts.detach().requires_grad_(True)
                r = mve_residual(x, self.enc)
                return _Pass(x, r, self.energy(x, r), None)
        with torch.no_grad():
            r, terms = mve_residual_terms(verts, self.enc)
            return _Pass(verts, r, self.energy(verts, r), terms)

    def jacobian_values(self, here: _Pass) -> torch.Tensor:
        """The value buffer of :func:`~torchsurf.descriptors.mve.free_jacobian_layout` at the
        pass's point: the ring blocks of the exact or the frozen-normal Jacobian (the
        block-diagonal one gathers from the latter) and the identity."""
        rings = self.enc.rings.neighbor
        values = here.x.new_empty(9 * (rings.numel() + 1))
        slabs = values.view(3, 3, -1)
        slabs[:, :, -1] = torch.eye(3).to(values)
        blocks = slabs[:, :, :-1].view(3, 3, *rings.shape).permute(2, 3, 0, 1)  # (n, K, 3, 3)
        if here.terms is None:
            blocks.copy_(mve_ring_jacobian(here.x.detach(), self.enc, "exact"))
        else:  # written straight into the buffer
            frozen_normal_blocks(here.terms, self.enc, out=blocks)
        return values

    def gradient(self, here: _Pass) -> torch.Tensor:
        """(V, 3) exact ``grad E`` at the pass's point, zero on fixed rows: autograd for the exact
        Jacobian, else in closed form from the pass's ring terms (:func:`mve_residual_vjp`)."""
        if here.terms is None:
            with torch.enable_grad():
                (grad,) = torch.autograd.grad(here.energy.sum(), here.x)
        else:
            grad = mve_residual_vjp(here.x, self.enc, here.terms, here.residual * self.free[:, None])
            grad = grad + self.cons.gradient(here.x)
        return grad * self.free[:, None]

    def direction(self, verts: torch.Tensor, residual: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
        """(V, 3) Gauss-Newton step ``p`` (zero on fixed rows) at ``verts`` with residual (V, 3)
        and the Jacobian's :meth:`jacobian_values` there."""
        if not self.free_ids.numel():
            return torch.zeros_like(verts)
        r = residual[self.free_ids].reshape(-1)
        J, Jt = values.index_select(0, self.j_index), values.index_select(0, self.jt_index)
        Jtm = SparseMatrix(self.pattern.csr(Jt))
        g = Jtm.matmul(r) + self.cons.gradient(verts)[self.free_ids].reshape(-1)
        if self.gn_solver == "direct":
            H = gram(self.pattern.coo(J), self.pattern.coo(Jt))
            p = -factorize(add_diagonal(H, self.penalty_diag)).solve(g)
        else:
            if self.preconditioner is None:
                self.preconditioner = self.ring_preconditioner()
            Jm, d = SparseMatrix(self.pattern.csr(J)), self.penalty_diag[:, None]
            p = -cg(lambda X: Jtm.matmul(Jm.matmul(X)) + d * X, g[:, None], rtol=PCG_RTOL, maxiter=PCG_MAXITER,
                    preconditioner=self.preconditioner, raise_on_fail=False, groups=self.groups3).solution[:, 0]
        return torch.zeros_like(verts).index_copy(0, self.free_ids, p.reshape(-1, 3))

    def ring_preconditioner(self):
        """Factorization of ``A_FF^T A_FF + mu S^T S`` with ``A = I - W`` the mean-value part of
        the residual (the Jacobian without its normal terms, the same for x, y and z): one
        system of the free-vertex count, applied to the three coordinates (built once per decode)."""
        pattern, index, index_t = free_ring_layout(self.enc, self.free)
        values = torch.cat([-self.enc.weights.reshape(-1), self.enc.weights.new_ones(1)])  # I - W
        A_FF, A_FFt = pattern.coo(values[index]), pattern.coo(values[index_t])
        factor = factorize(add_diagonal(gram(A_FF, A_FFt), self.penalty_diag[::3]), mode="simplicial")
        return lambda R: factor.solve(R.reshape(-1, 3)).reshape(R.shape)

    def step(self, state, active):
        v, energy = state["verts"], state["energy"]
        # the last line search's accepted pass is the pass at v: reuse its residual and graph
        here = self.carried[1] if self.carried is not None and self.carried[0] is v else self.evaluate(v)
        self.carried = None
        grad = self.gradient(here)
        p = self.direction(v, here.residual.detach(), self.jacobian_values(here))
        slope = item_sum(rowdot(p, grad), self.vb, self.n_items)
        grad_sq = item_sum(rowdot(grad, grad), self.vb, self.n_items)
        steepest = (slope >= 0) & (grad_sq > 0)  # frozen normals can miss descent: fall back
        p = torch.where(steepest[self.vb, None], -grad, p)
        slope = torch.where(steepest, -grad_sq, slope)
        alpha = torch.ones_like(energy)
        accepted = torch.zeros_like(energy)
        new, new_energy = v, energy
        pending = active & (slope < 0)
        for _ in range(MAX_BACKTRACKS + 1):
            if not bool(pending.any()):
                break
            trial = v + (alpha * pending)[self.vb, None] * p
            attempt = self.evaluate(trial)
            trial_energy = attempt.energy.detach()
            ok = pending & (trial_energy <= energy + self.c * alpha * slope)
            if bool((ok == active).all() & (accepted == 0).all()):  # every active mesh takes this trial
                self.carried = (trial, attempt)
                new, new_energy, accepted = trial, torch.where(ok, trial_energy, energy), torch.where(ok, alpha, 0.0)
                break
            new = torch.where(ok[self.vb, None], trial, new)
            new_energy = torch.where(ok, trial_energy, new_energy)
            accepted = torch.where(ok, alpha, accepted)
            pending = pending & ~ok
            alpha = torch.where(pending, alpha * SHRINK, alpha)
        return {"verts": new, "energy": new_energy, "alpha": accepted, "steepest": steepest}

    def residuals(self, state, prev):
        return stop_measure(state["verts"], prev["verts"], state["energy"], prev["energy"], self.vb, self.n_items)

    def energies(self, state):
        return state["energy"]


def decode_mve(enc: MeanValueEncoding, meshes: Meshes, fixed: torch.Tensor, fixed_positions: torch.Tensor,
               constraints: SoftConstraints | None = None, init: torch.Tensor | None = None,
               jacobian: str = "frozen_normal", max_iter: int = 100, tol: float = 1e-4, armijo_c: float = 1e-4,
               progress: bool = False, gn_solver: str = "pcg") -> DecodeResult:
    """GTT-MVE: ``argmin_V 1/2 |V - F(V; w, b)|^2 + mu/2 |S V - v̄|^2`` with ``V_B`` fixed.

    Args:
        enc: :func:`~torchsurf.descriptors.mean_value_encoding` of the source.
        meshes: the batch to decode (same topology as the source).
        fixed: (V,) bool Dirichlet vertices; must include every non-interior vertex (they
            have no descriptor). fixed_positions: (V, 3), read where fixed.
        constraints: optional soft constraints (``mu = 2 lambda`` in the thesis' terms).
        init: (V, 3) first iterate; default the batch's vertices (``V^(0) = V_S``, spec §6.3);
            fixed rows are replaced by ``fixed_positions``.
        jacobian: ``"frozen_normal"`` (thesis (3.23), default), ``"exact"`` or
            ``"block_diagonal"`` (see :func:`~torchsurf.descriptors.mve_jacobian`).
        max_iter, tol: stop rule (3.28) with ``eps`` in the denominators; armijo_c: the
            sufficient-decrease constant ``c`` (backtracking from 1, halving, at most 30 times).
        progress: show the loop's progress bar.
        gn_solver: ``"pcg"`` (default: CG to ``PCG_RTOL = 1e-4`` preconditioned by one
            factorization of the mean-value part ``(I - W)^T (I - W) + mu S^T S``; the thesis'
            steps up to that tolerance, about 20x faster on 65k unknowns) or ``"direct"``
            (factorize every iteration, as the thesis).

    Raises:
        InputError: bad shapes or options, or a free non-interior vertex.
        SolverError: a component without 3 non-collinear anchors (singular system).
    """
    where = "decode_mve"
    check_meshes(meshes, where)
    if not isinstance(enc, MeanValueEncoding):
        raise InputError(f"{where} takes a MeanValueEncoding, got {type(enc).__name__}")
    v = meshes.verts_packed().detach()
    if enc.n_verts != v.shape[0]:
        raise InputError(f"{where}: the encoding has {enc.n_verts} vertices, the batch {v.shape[0]}")
    if jacobian not in JACOBIANS:
        raise InputError(f"{where}: jacobian must be one of {JACOBIANS}, got {jacobian!r}")
    if gn_solver not in GN_SOLVERS:
        raise InputError(f"{where}: gn_solver must be one of {GN_SOLVERS}, got {gn_solver!r}")
    if not 0 < armijo_c < 1:
        raise InputError(f"{where}: armijo_c must be in (0, 1), got {armijo_c!r}")
    fixed, fixed_positions, cons = check_dirichlet(meshes, fixed, fixed_positions, constraints, where)
    loose = torch.nonzero(~enc.interior & ~fixed).reshape(-1)
    if loose.numel():
        raise InputError(f"{where}: vertices {format_indices(loose.tolist())} have no MVE descriptor (boundary, "
                         "isolated or non-manifold) and must be fixed")
    check_anchored(meshes, fixed, fixed_positions, cons, where, non_collinear=True)
    if init is None:
        init = v
    elif not isinstance(init, torch.Tensor) or init.shape != v.shape:
        raise InputError(f"{where}: init must have shape {tuple(v.shape)}, got "
                         f"{tuple(init.shape) if isinstance(init, torch.Tensor) else type(init).__name__}")
    init = torch.where(fixed[:, None], fixed_positions, init.detach().to(v))
    scheme = GaussNewtonScheme(enc, meshes, fixed, cons, init, jacobian, armijo_c, gn_solver)
    result = run(scheme, max_iter=max_iter, tol=tol, progress=progress)
    verts, last = result.state["verts"], scheme.carried
    scheme.carried = None  # the last trial's pass (with the exact Jacobian, its autograd graph)
    fid, pen = scheme.terms(verts, last[1].residual.detach() if last is not None and last[0] is verts else None)
    return DecodeResult(verts, result.iterations, result, energy_history(result), fid, pen, cons.mu)
