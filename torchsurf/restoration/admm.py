"""The ADMM of thesis §2.2 for the restoration energy (2.4), as a batched loop scheme.

Iteration k -> k+1 (minus sign convention on the multipliers): t-step (firm thresholding on
sharp edges, linear shrink elsewhere), N-step (one SPD solve ``(DᵀD + beta2/beta1 I) N = ...``
with three right-hand sides, then renormalisation), V-step (gradient descent with per-mesh
Armijo backtracking on ``J_V``, gradient in closed form (2.26)), then the multiplier updates.
``D``'s edge lengths are those of ``V^k`` and are frozen in the V-step.

Inside a step every per-row vector is coordinate-major, ``(3, N)``; the state holds their
``(N, 3)`` views (see :mod:`torchsurf.restoration.vstep`).

Differentiable mode (``differentiable=True``, run with ``torchsurf.loop.run(..., grad=True)``):
the iterations keep the autograd graph, so their output can be back-propagated to the input
vertices and to a tensor ``lam``. The gradient is the exact derivative of the unrolled iteration
map where that map is smooth: the N-step's direct solve is differentiated by its adjoint solve
(:func:`torchsurf.linalg.solve`), the V-step's inner gradient (2.26) is built from
differentiable operations (so second derivatives of ``J_V`` enter), and ``D``'s edge lengths
carry their dependence on ``V^k``. The discrete choices are locally constant and get no
gradient: the sharp-edge mask ``M_E``, the branch of the firm threshold, and the Armijo step
sizes (chosen on detached values). The map is therefore piecewise smooth, with kinks where one
of them switches.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..linalg import SparseMatrix, cg, solve
from ..linalg.segments import Segments
from ..loop import Scheme, relative_change
from ..ops.assembly import Pattern, entry_pattern
from ..structures.meshes import Meshes
from .energy import (
    JumpOperator,
    firm_threshold_scale,
    interior_edges,
    jump_operator,
    restoration_energy,
    sharp_edge_mask,
)
from .params import RestorationParams
from .vstep import FaceCorners, FaceFrame, Gather, SearchLine, dot, normal_term_gradient

#: Backtracking halvings before a V-step gives up on a mesh for this inner iteration.
MAX_BACKTRACKS = 40
#: Armijo trials evaluated per pass: the first (a doubled step) mostly fails and the second passes.
TRIALS_AT_ONCE = 2


@dataclass(frozen=True)
class Problem:
    """A restoration problem on a packed batch, in normalised coordinates.

    Attributes:
        meshes: the batch (its vertices are the ADMM's ``V^(0)``).
        target: (V, 3) fidelity target ``V_0``.
        vertex_mask: (V,) float ``M_V`` (1: keep close to the target, 0: damaged / free).
        edge_lock: (E,) long over ``meshes.topology.edges``: -1 free (``M_E`` from the sharp-edge
            test), 0 forced smooth, 1 forced sharp.
    """

    meshes: Meshes
    target: torch.Tensor
    vertex_mask: torch.Tensor
    edge_lock: torch.Tensor


def _per_mesh(params: Sequence[RestorationParams], name: str, like: torch.Tensor) -> torch.Tensor:
    return torch.tensor([getattr(p, name) for p in params], dtype=like.dtype, device=like.device)


def coordinate_major(x: torch.Tensor) -> torch.Tensor:
    """(3, N) contiguous coordinates of per-row vectors ``x`` (N, 3) (a view when ``x`` is the
    ``(N, 3)`` view of such a tensor, as the scheme's state is)."""
    return x.t().contiguous()


class RestorationScheme(Scheme):
    """Batched ADMM for eq. 2.4; one :class:`RestorationParams` per mesh.

    State (packed over the batch, ``(N, 3)`` views of coordinate-major tensors): ``verts``
    (V, 3), ``normals`` (F, 3) the ADMM variable ``N``, ``rho1`` (E_int, 3), ``rho2`` (F, 3),
    ``sharp`` (E_int,) bool ``M_E``, ``lengths`` (E_int,) edge lengths of ``verts``, ``step``
    (B,) last accepted gradient step, ``count`` (B,) iterations done, ``energy`` (B,) ``J`` of
    eq. 2.4 and the logged per-mesh primal residuals ``res_t`` = ``|t - DN|`` and ``res_n`` =
    ``|N - N(V)|`` (B,).

    Args:
        problem: the batch and its masks.
        params: one :class:`RestorationParams` per mesh.
        lam: optional (B,) fidelity weights replacing ``params[b].lam`` (may require grad).
        differentiable: keep the autograd graph through the iterations (module doc); needs
            ``n_solver="direct"``.
    """

    main_key = "verts"

    def __init__(self, problem: Problem, params: Sequence[RestorationParams], lam: torch.Tensor | None = None,
                 differentiable: bool = False):
        meshes = problem.meshes
        self.problem, self.params, self.n_items = problem, list(params), len(meshes)
        self.differentiable = differentiable
        shared = ("max_iter", "tol", "gd_steps", "n_solver", "cg_rtol", "cg_maxiter", "armijo_c1", "armijo_shrink",
                  "rho1_lengths", "refresh_from", "stop_rule", "energy_window")
        for name in shared:
            if len({getattr(p, name) for p in self.params}) > 1:
                raise InputError(f"restoration parameter {name} must be the same for every mesh of a batch")
        self.p0 = self.params[0]
        if differentiable and self.p0.n_solver != "direct":
            raise InputError("the differentiable restoration needs n_solver='direct' (its backward is the "
                             f"adjoint solve), got n_solver={self.p0.n_solver!r}")
        topo = meshes.topology
        self.faces = topo.faces
        n_verts, n_faces = meshes.verts_packed().shape[0], self.faces.shape[0]
        edge_ids, self.face_a, self.face_b = interior_edges(meshes)
        self.edges = topo.edges[edge_ids]
        self.lock = problem.edge_lock[edge_ids]
        self.vb, self.fb = meshes.vertex_batch, meshes.face_batch
        self.eb = self.vb[self.edges[:, 0]]
        v = meshes.verts_packed()
        if lam is not None and tuple(lam.shape) != (self.n_items,):
            raise InputError(f"lam must have shape ({self.n_items},), one per mesh, got {tuple(lam.shape)}")
        lam_v = (_per_mesh(self.params, "lam", v) if lam is None else lam)[self.vb]
        self.weight = lam_v * problem.vertex_mask  # lam M_V per vertex
        self.target = coordinate_major(problem.target)
        self.a = _per_mesh(self.params, "a", v)[self.eb]
        beta1_mesh = _per_mesh(self.params, "beta1", v)
        self.beta1 = beta1_mesh[self.eb]
        self.inv_beta1, self.inv_beta1_f = 1 / self.beta1, (1 / beta1_mesh)[self.fb]
        self.beta2 = _per_mesh(self.params, "beta2", v)[self.fb]
        self.ratio = self.beta2 * self.inv_beta1_f  # beta2 / beta1 per face
        self.threshold = _per_mesh(self.params, "threshold", v)[self.eb]
        self.smooth_weight = _per_mesh(self.params, "smooth_weight", v)[self.eb]
        self.gram = gram_pattern(self.face_a, self.face_b, n_faces)
        self.corners = FaceCorners(self.faces, n_verts)
        self.jump = jump_operator(v.detach(), self.edges, self.face_a, self.face_b, n_faces)
        self.edge_ends = (Gather(self.edges[:, 0]), Gather(self.edges[:, 1]))
        self.vert_segments = Segments.of(self.vb, self.n_items)
        self.face_segments = Segments.of(self.fb, self.n_items)
        self.edge_segments = Segments.of(self.eb, self.n_items)  # edges are sorted, so by mesh
        self.refresh = torch.tensor([p.refresh_every for p in self.params], device=v.device)
        self.any_refresh = any(p.refresh_every for p in self.params)

    def item_index(self):
        return {"verts": self.vb, "normals": self.fb, "rho2": self.fb, "rho1": self.eb, "sharp": self.eb,
                "lengths": self.eb}

    def _sharp(self, normals: torch.Tensor) -> torch.Tensor:
        """(E_int,) ``M_E`` from face normals (3, F) and the edge locks."""
        free = sharp_edge_mask(normals.t(), self.face_a, self.face_b, self.threshold)
        return torch.where(self.lock < 0, free, self.lock > 0)

    def edge_lengths(self, verts: torch.Tensor) -> torch.Tensor:
        """(E_int,) lengths of the interior edges for vertices (3, V)."""
        d = self.edge_ends[0](verts) - self.edge_ends[1](verts)
        return dot(d, d).sqrt()

    def init(self):
        v = self.problem.meshes.verts_packed()
        v = coordinate_major(v if self.differentiable else v.detach())
        n = self.corners.frame(v).normals
        lengths = self.edge_lengths(v)
        sharp = self._sharp(n)
        zeros_b = v.new_zeros(self.n_items)
        state = {"verts": v.t(), "normals": n.t(), "rho1": v.new_zeros(3, self.edges.shape[0]).t(),
                 "rho2": torch.zeros_like(n).t(), "sharp": sharp, "lengths": lengths,
                 "step": torch.full_like(zeros_b, self.p0.step_init), "count": zeros_b.clone(),
                 "res_t": zeros_b.clone(), "res_n": zeros_b.clone(), "energy": self._energy(v, n, lengths, sharp)}
        if self.p0.stop_rule == "energy":  # J of the last energy_window iterations
            state["energy_window"] = state["energy"].detach()[:, None].repeat(1, self.p0.energy_window)
        return state

    # ---- the three sub-steps (coordinate-major operands) -----------------------------------
    def t_step(self, DN: torch.Tensor, rho1: torch.Tensor, sharp: torch.Tensor) -> torch.Tensor:
        """(3, E_int) minimiser over ``t`` (thesis 2.20-2.21) for ``DN`` and ``rho1`` (3, E_int)."""
        smooth = (~sharp).to(DN.dtype) * self.smooth_weight
        r = (self.beta1 * DN + rho1) / (self.beta1 + 2 * smooth)
        return r * torch.where(sharp, firm_threshold_scale(dot(r, r).sqrt(), self.beta1, self.a), 1.0)

    def n_step(self, D: JumpOperator, t: torch.Tensor, rho1: torch.Tensor, rho2: torch.Tensor,
               normals_v: torch.Tensor, guess: torch.Tensor) -> torch.Tensor:
        """(3, F) unit normals solving ``(DᵀD + c I) N = c N(V) + rho2/beta1 + Dᵀ(t - rho1/beta1)``
        (``t``, ``rho1`` (3, E_int); ``rho2``, ``normals_v`` = ``N(V)`` and the CG ``guess`` (3, F))."""
        c = self.ratio
        rhs = c * normals_v + rho2 * self.inv_beta1_f + D.adjoint(t - rho1 * self.inv_beta1)
        diagonal = D.gram_diagonal() + c
        sq = D.lengths ** 2
        source = torch.cat([diagonal, -sq, -sq])
        if self.p0.n_solver == "direct":
            sol = solve(self.gram.build(source), rhs.t().contiguous()).t()
        else:  # CSR products on the pattern built once; Jacobi from the diagonal at hand
            A = SparseMatrix(self.gram.sparsity.csr(source.detach().index_select(0, self.gram.perm)))
            inv_diagonal = diagonal.detach().reciprocal()[:, None]
            sol = cg(A, rhs.t(), x0=guess.t(), rtol=self.p0.cg_rtol, maxiter=self.p0.cg_maxiter,
                     preconditioner=lambda R: R * inv_diagonal, raise_on_fail=False, groups=self.face_segments
                     ).solution.t()
        return sol * dot(sol, sol).clamp(min=torch.finfo(sol.dtype).tiny).rsqrt()

    def vstep_energy(self, verts: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """(B,) ``J_V`` up to a constant: ``lam/2 |M_V (V - V_0)|² + <z, N(V)>`` (thesis §2.2.3)
        for ``verts`` (3, V) and ``z`` (3, F): what :meth:`vstep_gradient` differentiates and
        :meth:`armijo_steps` lowers."""
        d = verts - self.target
        return (self.vert_segments.sum(0.5 * self.weight * dot(d, d))
                + self.face_segments.sum(dot(z, self.corners.frame(verts).normals)))

    def vstep_gradient(self, verts: torch.Tensor, z: torch.Tensor, frame: FaceFrame | None = None) -> torch.Tensor:
        """(3, V) gradient of ``J_V`` in ``verts`` (3, V) (closed form, thesis eq. 2.26); ``z``
        (3, F) is ``rho2 - beta2 N`` and ``frame`` the :class:`FaceFrame` of ``verts`` if at hand.

        Built from differentiable torch operations, so in differentiable mode its own derivative
        (the second derivatives of ``J_V``) enters the unrolled gradient.
        """
        frame = self.corners.frame(verts) if frame is None else frame
        return self.weight * (verts - self.target) + normal_term_gradient(frame, z, self.corners)

    @torch.no_grad()
    def armijo_steps(self, verts: torch.Tensor, grad: torch.Tensor, line: SearchLine, step: torch.Tensor,
                     active: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-mesh Armijo backtracking (thesis 2.28) along ``-grad`` (3, V) from ``verts`` (3, V).

        The first trial is ``min(2 * step, step_max)``, halved (``armijo_shrink``) until
        ``J_V`` falls by at least ``c1 * step * |grad|²``. The change of ``J_V`` is exact in
        each term: the fidelity's is a quadratic in the step from per-mesh sums, the normal
        term's is summed from per-face differences on the ``line`` (:class:`SearchLine`).
        Computed without autograd: the steps are locally constant functions of the inputs.

        Returns:
            ``(taken, step)``, both (B,): the accepted step (0 where none was accepted or the
            mesh is inactive) and the updated last accepted step.
        """
        p = self.p0
        gg = dot(grad, grad)
        sums = self.vert_segments.sum(torch.stack([self.weight * dot(grad, verts - self.target),
                                                   0.5 * self.weight * gg, gg]), dim=1)
        linear, quadratic, gsq = -sums[0], sums[1], sums[2]
        start = line.normal_term(0.0)
        trial_step = torch.minimum(2 * step, torch.full_like(step, p.step_max))
        pending = active & (gsq > 0)
        taken = torch.zeros_like(step)
        tried = 0
        while tried < MAX_BACKTRACKS and bool(pending.any()):
            # TRIALS_AT_ONCE successive halvings in one pass over the faces; the first that
            # passes is the one sequential backtracking would take
            k = min(TRIALS_AT_ONCE, MAX_BACKTRACKS - tried)
            trials = trial_step * p.armijo_shrink ** torch.arange(k, dtype=step.dtype, device=step.device)[:, None]
            s = trials * pending  # (k, B); zero steps leave J_V unchanged
            normal_change = self.face_segments.sum(line.normal_term(self.face_segments.expand(s, dim=1)) - start, dim=1)
            ok = s * (linear + s * quadratic) + normal_change <= -p.armijo_c1 * trials * gsq
            passed = ok.any(0)
            first = trials.gather(0, ok.to(torch.uint8).argmax(0, keepdim=True))[0]
            accept = pending & passed
            taken = torch.where(accept, first, taken)
            step = torch.where(accept, first, step)
            pending = pending & ~passed
            trial_step = torch.where(pending, trials[-1] * p.armijo_shrink, trial_step)
            tried += k
        return taken, step

    def v_step(self, verts: torch.Tensor, z: torch.Tensor, step: torch.Tensor, active: torch.Tensor,
               frame: FaceFrame | None = None) -> tuple[torch.Tensor, torch.Tensor, FaceFrame]:
        """``gd_steps`` gradient steps with per-mesh Armijo backtracking (thesis 2.28) from
        ``verts`` (3, V) for ``z`` (3, F).

        Returns the new vertices (3, V), the last accepted step per mesh (B,) and the new
        vertices' :class:`FaceFrame`.
        """
        frame = self.corners.frame(verts) if frame is None else frame
        for _ in range(self.p0.gd_steps):
            grad = self.vstep_gradient(verts, z, frame)
            line = SearchLine.along(frame, grad, self.corners, z)
            taken, step = self.armijo_steps(verts.detach(), grad.detach(), line, step, active)
            verts = verts - self.vert_segments.expand(taken) * grad
            frame = line.frame_at(self.face_segments.expand(taken))
            del grad, line  # freed before the next step builds its own (0.2 GB at a million faces)
        return verts, step, frame

    def _energy(self, verts: torch.Tensor, normals_v: torch.Tensor, lengths: torch.Tensor, sharp: torch.Tensor
                ) -> torch.Tensor:
        """(B,) ``J`` of eq. 2.4 from the vertices (3, V), their face normals (3, F) and edge lengths."""
        return restoration_energy(verts, self.target, normals_v, self.jump.with_lengths(lengths), self.weight, sharp,
                                  self.a, self.vert_segments, self.edge_segments, self.smooth_weight)

    def step(self, state, active):
        v, n, rho1, rho2 = (coordinate_major(state[k]) for k in ("verts", "normals", "rho1", "rho2"))
        sharp = state["sharp"]
        D = self.jump.with_lengths(state["lengths"] if self.differentiable else state["lengths"].detach())
        frame = self.corners.frame(v)
        t = self.t_step(D.apply(n), rho1, sharp)
        n_new = self.n_step(D, t, rho1, rho2, frame.normals, n)
        z = rho2 - self.beta2 * n_new
        v_new, step, frame = self.v_step(v, z, state["step"], active, frame)
        nv_new = frame.normals
        lengths = self.edge_lengths(v_new)
        D_rho = D if self.p0.rho1_lengths == "previous" else D.with_lengths(lengths)
        gap_t = t - D_rho.apply(n_new)
        gap_n = n_new - nv_new
        count = state["count"] + 1
        if self.any_refresh:
            due = (self.refresh > 0) & (torch.remainder(count, self.refresh.clamp(min=1)) == 0)
            source = nv_new if self.p0.refresh_from == "verts" else n_new
            sharp = torch.where(due[self.eb], self._sharp(source), sharp)
        new = {"verts": v_new.t(), "normals": n_new.t(), "rho1": (rho1 - self.beta1 * gap_t).t(),
               "rho2": (rho2 - self.beta2 * gap_n).t(), "sharp": sharp, "lengths": lengths, "step": step,
               "count": count, "res_t": self.edge_segments.sum(dot(gap_t, gap_t)).sqrt(),
               "res_n": self.face_segments.sum(dot(gap_n, gap_n)).sqrt(),
               "energy": self._energy(v_new, nv_new, lengths, sharp)}
        if "energy_window" in state:
            new["energy_window"] = torch.cat([state["energy_window"][:, 1:], new["energy"].detach()[:, None]], 1)
        return new

    def residuals(self, state, prev):
        """Per mesh, the relative change of the centred vertices (stop rule 2.30) or, for
        ``stop_rule="energy"``, the relative fall of ``J`` per iteration over the window."""
        if "energy_window" not in state:
            return relative_change(state["verts"], prev["verts"], self.vb, self.n_items)
        then, now = prev["energy_window"][:, 0], state["energy"].detach()
        fall = (then - now).abs() / (self.p0.energy_window * now.abs().clamp(min=torch.finfo(now.dtype).tiny))
        return torch.where(state["count"] < self.p0.energy_window, torch.ones_like(fall), fall)

    def energies(self, state):
        """(B,) ``J`` of eq. 2.4 at the current vertices and mask (normalised units), computed in
        the step from the quantities it already holds."""
        return state["energy"]


def gram_pattern(face_a: torch.Tensor, face_b: torch.Tensor, n_faces: int) -> Pattern:
    """(F, F) pattern of ``DᵀD + diag(c)``: source layout ``F`` diagonal values, then the
    ``(a, b)`` and the ``(b, a)`` entries of every interior edge."""
    ar = torch.arange(n_faces, device=face_a.device)
    return entry_pattern(torch.cat([ar, face_a, face_b]), torch.cat([ar, face_b, face_a]), (n_faces, n_faces))
