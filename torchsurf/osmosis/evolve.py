"""One entry point from data in ``[0, 1]`` to an osmosis result: offset, model, scheme, loop."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from torch import Tensor

from ..loop import RunResult, run
from .images import check_images, positive
from .linear import LinearOsmosis
from .nonlinear import NonlinearOsmosis
from .params import OsmosisParams
from .schemes import ExplicitOsmosis, SemiImplicitOsmosis


@dataclass
class OsmosisResult:
    """Outcome of :func:`evolve`.

    Attributes:
        image: ``(B, C, H, W)`` result with the offset removed (not clipped; a written PNG is
            ``quantize(image)``).
        run: the loop's :class:`~torchsurf.loop.RunResult` (state ``"u"`` still offset).
        params: the parameters used.
        backend: what solved the semi-implicit steps (``"superlu"``, ``"pardiso"``, ``"amg"``,
            ``"bicgstab"``; ``None`` for the explicit scheme).
    """

    image: Tensor
    run: RunResult
    params: OsmosisParams
    backend: str | None = None

    def report(self) -> dict:
        """JSON-ready summary: parameters, solver backend, steps per image, stop reason, seconds,
        residuals."""
        r = self.run
        return {"params": asdict(self.params), "backend": self.backend, "steps": r.iterations.tolist(),
                "stop_reason": r.stop_reason,
                "converged": r.converged.tolist(), "seconds": r.elapsed,
                "residuals": [[float(x) for x in row] for row in r.history.residuals.T]}


def build_model(v: Tensor, active: Tensor | None, params: OsmosisParams):
    """The osmosis model of ``params.model`` for the guidance ``v (B, C, H, W) > 0`` (offset
    added) and the drift-active pixels ``active (B, 1, H, W)``."""
    if params.model == "linear":
        return LinearOsmosis(v, active, params.edge_rule, params.h)
    return NonlinearOsmosis(v, active, params.edge_rule, params.h, params.eps, params.p, params.g_form,
                            params.boundary)


def evolve(u0: Tensor, v: Tensor, active: Tensor | None, params: OsmosisParams, reference: Tensor | None = None,
           progress: bool = True, time_budget: float | None = None) -> OsmosisResult:
    """Evolve osmosis from ``u0`` with guidance ``v``, both ``(B, C, H, W)`` in ``[0, 1]``
    (``params.offset`` is added here and removed from the result).

    Args:
        active: ``(B, 1, H, W)`` bool drift-active pixels, or ``None`` (canonical everywhere).
        reference: ``(B, C, H, W)`` ground truth in ``[0, 1]``, needed by ``stop="mse"``.
        progress: tqdm bar; time_budget: seconds (``None``: unlimited).
    """
    u0p = positive(u0, params.offset, "u0")
    vp = u0p if v is u0 else positive(v, params.offset, "v")  # shadow removal starts from v: one copy
    model = build_model(vp, active, params)
    ref = None if reference is None else check_images(reference, "reference")
    if params.scheme == "explicit":
        scheme = ExplicitOsmosis(model, u0p, params.tau, params.stop, ref, params.offset)
    else:
        scheme = SemiImplicitOsmosis(model, u0p, params.tau, params.stop, ref, params.offset, params.solver,
                                     params.krylov_rtol, params.krylov_maxiter)
    tol = 0.0 if params.stop == "steps" else params.tol
    result = run(scheme, max_iter=params.max_steps, tol=tol, progress=progress, time_budget=time_budget)
    return OsmosisResult(result.state["u"] - params.offset, result, params, getattr(scheme, "backend", None))
