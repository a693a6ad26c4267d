"""Time stepping of osmosis as :class:`torchsurf.loop.Scheme` s (spec §4.4).

* :class:`ExplicitOsmosis`: ``u^{k+1} = (I + tau A(u^k)) u^k``. Mass and positivity are kept
  only for ``tau <= 1 / max_i |a_ii(u^k)|`` (Thm 6.2.1); the bound is recomputed every step and
  a larger ``tau`` raises :class:`~torchsurf.errors.StabilityError`.
* :class:`SemiImplicitOsmosis`: ``(I - tau A(u^k)) u^{k+1} = u^k``, ``A`` lagged at ``u^k``; one
  sparse non-symmetric solve per step and channel. ``I - tau A`` is a column diagonally
  dominant M-matrix, so mass and positivity hold for every ``tau > 0``.

Solvers of the semi-implicit step (``solver``; :func:`select_solver` resolves it per system size):

* ``"direct"`` -- an exact LU on the host (``torch.sparse.spsolve`` has no CPU kernel). SuperLU
  through scipy, with the minimum-degree ordering of ``A + A^T`` (40 % less fill than COLAMD on
  the 5-point stencil) and diagonal pivots, which Gaussian elimination on a column diagonally
  dominant matrix keeps stable without row exchanges; the (image, channel) systems of a step run
  on ``torch.get_num_threads()`` threads. From :data:`PARDISO_MIN_NODES` unknowns on CPU tensors,
  MKL PARDISO when the optional pypardiso loads (:mod:`torchsurf.linalg.pardiso`: nested
  dissection, one symbolic analysis for every system of the grid, ``torch.get_num_threads()``
  MKL threads, one system at a time): its factorization grows more slowly and holds less fill.
* ``"amg"`` -- BiCGStab preconditioned by classical AMG (optional pyamg,
  :mod:`torchsurf.linalg.amg`) on ``(I - tau A) D_v``, warm start from ``u^k``, ``rtol``
  relative residual: memory and time about linear in the pixels, for the linear model (on the
  non-linear model's ``g ~ 1e7`` coefficients it stalls). Without pyamg, or on CUDA, it is
  ``"direct"``.
* ``"superlu"``, ``"pardiso"`` -- that LU at any size.
* ``"auto"`` (default) -- ``"amg"`` for a constant (linear) model from :data:`AMG_MIN_NODES`
  unknowns, otherwise ``"direct"``.
* ``"bicgstab"`` -- torch BiCGStab (:func:`torchsurf.linalg.bicgstab`, Jacobi, warm start from
  ``u^k``) on the block-diagonal system of all channels, device-native but slow or non-convergent
  for the strongly varying ``g`` of the non-linear model, and only as mass-conserving as its
  tolerance (spec §6.5).

The linear model's constant matrix is factored once per channel (AMG: one hierarchy per image,
built on the mean of its channels' scaled matrices, each channel smoothing with its own).

Stopping rules (the per-item residual the loop compares with ``tol``): ``"steps"`` (a fixed
number of steps, ``T / tau + 1`` as the authors' ``t = 0:tau:T``), ``"mse"`` (MSE of
``u - offset`` against a ground truth), ``"change"`` (mean absolute change
``sum |u^{k+1} - u^k| / (C H W)``, the authors' "relative change"), ``"relative"``
(``||u^{k+1} - u^k|| / ||u^k||``).
"""

from __future__ import annotations

import functools
import warnings
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse.linalg
import torch
from torch import Tensor

from ..errors import InputError, StabilityError
from ..linalg import add_diagonal, bicgstab, to_scipy
from ..linalg.amg import AMGSolver, amg_available
from ..linalg.pardiso import PardisoLU, pardiso_available
from ..loop import Scheme, relative_change

STOP_RULES = ("steps", "mse", "change", "relative")
SOLVERS = ("auto", "direct", "superlu", "pardiso", "amg", "bicgstab")
#: unknowns per system from which ``"direct"`` uses PARDISO (when it loads) instead of SuperLU.
#: Factor + solve of one non-linear step's system, 1 thread: 0.15 s against 0.32 s at 76,800
#: pixels, 0.8 s against 1.95 s at 307,200; loading MKL costs 1 s once per process.
PARDISO_MIN_NODES = 100_000
#: unknowns per system from which ``"auto"`` uses AMG for a constant model (when pyamg loads):
#: a constant model keeps a factor per channel; a 1920 x 1440 RGB run peaks at 8.5 GB with
#: PARDISO's three factors against 1.95 GB with AMG (docs/osmosis-megapixel.md).
AMG_MIN_NODES = 1_000_000


def lu_factor(M, ordering: str = "MMD_AT_PLUS_A"):
    """SuperLU factorization of a column diagonally dominant ``M (n, n)``, a sparse COO tensor or
    a scipy matrix, with diagonal pivots (module doc). ``ordering``: SuperLU's ``permc_spec``;
    minimum degree on ``A + A^T`` suits the image grid, ``"COLAMD"`` mesh graphs (27x faster
    factorization on a 41k-vertex icosphere, where minimum degree builds poor supernodes)."""
    M = to_scipy(M) if isinstance(M, Tensor) else M
    return scipy.sparse.linalg.splu(M.tocsc(), permc_spec=ordering,
                                    diag_pivot_thresh=0.0, options={"SymmetricMode": True})


def select_solver(solver: str, n: int, constant: bool, device: torch.device) -> str:
    """The backend of ``solver`` (module doc) for systems of ``n`` unknowns on ``device``:
    ``"superlu"``, ``"pardiso"``, ``"amg"`` or ``"bicgstab"``. The optional CPU backends run only
    on CPU tensors and when their package loads; otherwise ``"amg"`` falls back to ``"direct"``
    and PARDISO to SuperLU (with a warning where one was asked for by name)."""
    if solver not in SOLVERS:
        raise InputError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if solver in ("bicgstab", "superlu"):
        return solver
    requested, cpu = solver, torch.device(device).type == "cpu"
    if solver == "auto":
        solver = "amg" if constant and n >= AMG_MIN_NODES else "direct"
    if solver == "amg" and not (cpu and amg_available()):
        solver = "direct"
    if solver == "direct":
        solver = "pardiso" if n >= PARDISO_MIN_NODES else "superlu"
    if solver == "pardiso" and not (cpu and pardiso_available()):
        solver = "superlu"
    if requested in ("amg", "pardiso") and solver != requested:
        warnings.warn(f"solver={requested!r} needs CPU tensors and {'pyamg' if requested == 'amg' else 'pypardiso'}"
                      f": {solver} runs instead", stacklevel=3)
    return solver


def threaded(fn, jobs: list) -> list:
    """``[fn(job) for job in jobs]`` on up to ``torch.get_num_threads()`` threads (SuperLU and
    the scipy triangular solves release the GIL, so independent systems run in parallel)."""
    workers = min(len(jobs), torch.get_num_threads())
    if workers <= 1:
        return [fn(job) for job in jobs]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(fn, jobs))


class _OsmosisScheme(Scheme):
    """State ``{"u": (B, C, *nodes)}`` (images: ``(B, C, H, W)``), one item per image or graph
    signal; residuals by the stopping rule. A model provides ``v`` (the state's shape), ``flux``
    (an :class:`~torchsurf.osmosis.flux.EdgeFlux` on the ``prod(nodes)`` nodes), ``constant``
    and ``coefficients(u) -> (c, theta)`` of shape ``(B, C, E)``."""

    main_key = "u"

    def __init__(self, model, u0: Tensor, tau: float, stop: str = "relative", reference: Tensor | None = None,
                 offset: float = 0.0):
        if not isinstance(u0, Tensor) or not bool(torch.isfinite(u0).all()):
            raise InputError("u0 must be a finite tensor")
        u0 = u0.to(model.v.dtype)
        if u0.shape != model.v.shape:
            raise InputError(f"u0 {tuple(u0.shape)} and v {tuple(model.v.shape)} must have one shape")
        if bool((u0 <= 0).any()):
            raise InputError(f"u0 must be > 0 (min {float(u0.min()):.3g}); add an offset")
        if not (isinstance(tau, (int, float)) and tau > 0 and np.isfinite(tau)):
            raise InputError(f"tau must be a finite number > 0, got {tau!r}")
        if stop not in STOP_RULES:
            raise InputError(f"stop must be one of {STOP_RULES}, got {stop!r}")
        if stop == "mse":
            if reference is None:
                raise InputError("stop='mse' needs a ground-truth reference image")
            reference = reference.to(u0.dtype)
            if reference.shape != u0.shape:
                raise InputError(f"reference {tuple(reference.shape)} must have the shape of u0 {tuple(u0.shape)}")
        self.model, self.u0, self.tau, self.stop = model, u0, float(tau), stop
        self.reference, self.offset = reference, float(offset)
        self.n_items = u0.shape[0]

    def init(self):
        return {"u": self.u0.clone()}

    def residuals(self, state, prev):
        u, old = state["u"], prev["u"]
        if self.stop == "mse":
            return (u - self.offset - self.reference).square().flatten(1).mean(1)
        if self.stop == "change":
            return (u - old).abs().flatten(1).mean(1)
        return relative_change(u, old, None, self.n_items)


class ExplicitOsmosis(_OsmosisScheme):
    """Explicit Euler ``u^{k+1} = u^k + tau A(u^k) u^k`` of an osmosis model (module doc).

    Args:
        model: :class:`~torchsurf.osmosis.LinearOsmosis` or :class:`~torchsurf.osmosis.NonlinearOsmosis`.
        u0: ``(B, C, H, W)`` initial images, ``> 0``.
        tau: time step; must not exceed ``1 / max |a_ii(u^k)|`` at any step.
        stop, reference, offset: stopping rule (module doc), ground truth ``(B, C, H, W)`` in
            ``[0, 1]`` for ``"mse"``, and the offset removed before comparing with it.
    """

    def __init__(self, model, u0, tau, stop="relative", reference=None, offset=0.0):
        super().__init__(model, u0, tau, stop, reference, offset)
        self.steps_taken = 0  # only names the step in a StabilityError

    def _max_diagonal(self, c: Tensor, theta: Tensor) -> Tensor:
        return self.model.flux.diagonal(c, theta).abs().flatten(1).amax(1)

    def bound(self, u: Tensor) -> Tensor:
        """Per-item explicit stability bound ``1 / max_i |a_ii(u)|`` ``(B,)`` at the state ``u``."""
        return 1.0 / self._max_diagonal(*self.model.coefficients(u))

    def step(self, state, active):
        u = state["u"]
        self.steps_taken += 1
        c, theta = self.model.coefficients(u)
        a = self._max_diagonal(c, theta)
        worst = float(a[active].max()) if bool(active.any()) else 0.0
        if self.tau * worst > 1.0 + 1e-12:
            raise StabilityError(f"explicit osmosis step {self.steps_taken}: tau = {self.tau:.6g} exceeds the "
                                 f"stability bound 1/max|a_ii| = {1.0 / worst:.6g}; lower tau or use the "
                                 "semi-implicit scheme")
        flat = u.reshape(u.shape[0], u.shape[1], -1)
        return {"u": (flat + self.tau * self.model.flux.apply(flat, c, theta)).reshape(u.shape)}


class SemiImplicitOsmosis(_OsmosisScheme):
    """Semi-implicit step ``(I - tau A(u^k)) u^{k+1} = u^k`` of an osmosis model (module doc).

    Args:
        model, u0, tau, stop, reference, offset: as :class:`ExplicitOsmosis` (any ``tau > 0``).
        solver: one of :data:`SOLVERS` (module doc).
        rtol, maxiter: tolerance and iteration limit of the Krylov solvers (AMG, BiCGStab).

    Attributes:
        backend: what runs the solves, ``"superlu"``, ``"pardiso"``, ``"amg"`` or ``"bicgstab"``.
    """

    def __init__(self, model, u0, tau, stop="relative", reference=None, offset=0.0, solver: str = "auto",
                 rtol: float = 1e-10, maxiter: int = 5000):
        super().__init__(model, u0, tau, stop, reference, offset)
        self.backend = select_solver(solver, model.flux.n, model.constant, u0.device)
        self.solver, self.rtol, self.maxiter = solver, float(rtol), int(maxiter)
        self._factors: dict[tuple[int, int], object] = {}  # constant model: rhs -> x per (image, channel)
        self._pardiso: PardisoLU | None = None  # one analysis of the grid for every system

    def _system(self, c: Tensor, theta: Tensor) -> Tensor:
        return add_diagonal(self.model.flux.matrix(c, theta), 1.0, scale=-self.tau)

    def _host_solver(self, M, slot: int):
        """``rhs -> x`` for the host matrix ``M`` of the ``slot``-th system of a step (LU backends)."""
        if self.backend == "superlu":
            return lu_factor(M).solve
        if not self.model.constant:  # one factor at a time, every system on one analysis
            slot = 0
        if self._pardiso is None:  # the analysis, and M factored into slot 0
            systems = self.u0.shape[0] * self.u0.shape[1] if self.model.constant else 1
            self._pardiso = PardisoLU(M, systems, torch.get_num_threads())
            if slot:
                self._pardiso.refactor(M.data, slot)
        else:
            self._pardiso.refactor(M.data, slot)
        return functools.partial(self._pardiso.solve, slot=slot)

    def _amg_solvers(self, c: Tensor, theta: Tensor, b: int) -> dict:
        """``rhs -> x`` of every channel of image ``b``: one AMG hierarchy for its channels, each
        system scaled by its ``v`` (the near-null vector of the drift part of ``A``); each host
        matrix is made when the solver reads it (one at a time)."""
        C = c.shape[1]
        scales = [self.model.v[b, ch].reshape(-1).cpu().numpy() for ch in range(C)]
        amg = AMGSolver(lambda ch: self.model.flux.implicit_system(c[b, ch], theta[b, ch], self.tau), scales,
                        self.rtol, self.maxiter)
        return {(b, ch): functools.partial(amg.solve, k=ch) for ch in range(C)}

    def _direct(self, flat: Tensor, u: Tensor, items: list[int]) -> Tensor:
        """One host solve per (image, channel): SuperLU's on threads, PARDISO's and AMG's one
        after the other (PARDISO threads inside)."""
        coefficients, solvers = [], dict(self._factors)  # the constant model's, or this step's
        C = flat.shape[1]
        out = flat.clone()

        def solve(job: tuple[int, int]) -> None:
            b, ch = job
            solver = solvers.get(job)
            if solver is None:
                if not coefficients:
                    coefficients.extend(self.model.coefficients(u))
                c, theta = coefficients
                if self.backend == "amg":  # the image's other channels share the hierarchy
                    new = self._amg_solvers(c, theta, b)
                    solvers.update(new)
                else:  # a lagged model's factor goes after its solve
                    new = {job: self._host_solver(self.model.flux.implicit_system(c[b, ch], theta[b, ch], self.tau),
                                                  b * C + ch)}
                if self.model.constant:
                    self._factors.update(new)
                solver = new[job]
            x = solver(flat[b, ch].cpu().numpy())  # AMG starts from u^k
            out[b, ch] = torch.from_numpy(x).to(flat.device)  # each solution in place as it comes

        jobs = [(b, ch) for b in items for ch in range(C)]
        if self.backend == "superlu":
            if any(job not in solvers for job in jobs):
                coefficients.extend(self.model.coefficients(u))  # before the threads share it
            threaded(solve, jobs)
        else:
            for job in jobs:
                solve(job)
        return out

    def _krylov(self, flat: Tensor, u: Tensor, items: list[int]) -> Tensor:
        c, theta = self.model.coefficients(u)
        out = flat.clone()
        rhs = flat[items].reshape(-1)
        M = self._system(c[items].reshape(-1, c.shape[-1]), theta[items].reshape(-1, c.shape[-1]))
        x = bicgstab(M, rhs, x0=rhs, rtol=self.rtol, maxiter=self.maxiter, preconditioner="jacobi").solution
        out[items] = x.reshape(flat[items].shape)
        return out

    def step(self, state, active):
        u = state["u"]
        items = active.nonzero()[:, 0].tolist()
        flat = u.reshape(u.shape[0], u.shape[1], -1)
        solve = self._krylov if self.backend == "bicgstab" else self._direct
        return {"u": solve(flat, u, items).reshape(u.shape)}
