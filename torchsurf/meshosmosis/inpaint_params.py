"""Parameters of mesh inpainting by NCC osmosis (spec ch. 7 §2.6 and §3 [D] defaults), mirrored in
``configs/inpaint.yaml``."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

from ..config import check_choices, check_positive, load_dataclass
from ..errors import InputError
from ..ops.graphs import MESH_WEIGHTS
from ..osmosis.graph import GRAPH_SCHEMES
from ..restoration.holes import FAIRINGS

_NULLABLE = {"submesh_rings": int, "anchor": int}
INITIALS = ("faired", "damaged")
_CHOICES = {"initial": INITIALS, "scheme": GRAPH_SCHEMES, "weights": MESH_WEIGHTS, "patch_fairing": FAIRINGS}


@dataclass(frozen=True)
class InpaintParams:
    """Settings of :func:`~torchsurf.meshosmosis.inpaint_mesh`.

    Attributes:
        scheme: ``"implicit"`` (preferred, spec §2.6 [R]) or ``"explicit"`` osmosis steps.
        tau: time step (the explicit scheme needs ``tau < 1 / max |A_ii|``).
        tol, max_steps: stop rule (7.14), relative change ``|u^k+1 - u^k| / |u^k|``.
        eps: positivity offset (7.15) ``m_c = min_i delta_ic - eps * range_c``, relative to each
            channel's data range (spec pitfall 1: the result depends on it).
        weights: graph weights of the osmosis (``"uniform"``, ``"cotan"`` clamped, ...).
        submesh_rings: ``r_S``, rings of ``M_S`` around the ROI (spec §2.5), Dirichlet data on
            ``∂M_S``; ``None`` runs on the whole mesh with Neumann osmosis and an anchored
            least-squares reconstruction (1.33). Default 1, not the spec's suggested 3: every
            extra ring lets the diffusive ROI edges bend the NCC of the preserved ring around
            it (the boundary layer of pitfall 2), and the repair error grows with ``r_S``
            (sphere, fandisk and bunny damages, ``scripts/bench_inpaint.py``). With ``r_S = 1``
            the free vertices are the ROI itself, so the osmosis is the diffusion of the NCC
            with Dirichlet data on the ring around the ROI.
        restrict: with ``submesh_rings``, solve on ``M_S`` only (default); ``False`` solves the
            same Dirichlet problem on the whole mesh (every vertex outside ``M_S``'s interior
            fixed), which gives the same result and is only there to measure the acceleration.
        roi_rings: grow the given ROI by this many rings first.
        anchor: full-mesh mode only: vertex id of the one anchor (``None``: per component the
            vertex farthest from the ROI, spec §2.4 [D]).
        rescale: full-mesh mode only: divide the steady state by the mass bias ``c`` (the
            median of ``u*/u_R`` outside the ROI, spec pitfall 2). Not in the thesis; the
            default ``False`` keeps its (biased) steady state.
        initial: repair mode, the geometry ``M`` whose NCC operator ``N_w`` (weights and normals)
            rebuilds the ROI: ``"faired"`` (default) -- the ROI replaced by the bi-Laplacian
            (cotangent) fairing of the preserved surface around it, as a hole's coarse patch;
            ``"damaged"`` -- ``M = M_1`` as the thesis. ``N_w`` of a noisy or crushed ROI bends
            the reconstruction (spec pitfall 8): on the bunny's noise case of
            ``scripts/bench_inpaint.py`` the repair gains 4.6x with ``"damaged"``, 7.9x with
            ``"faired"``; the fairing alone gains 6.0x.
        patch_fairing: fairing of the coarse patches of ``roi="holes"``
            (:func:`~torchsurf.restoration.holes.close_holes`).
        keep_longest_open: with ``roi="holes"``, leave the longest border loop open.
        samples: surface samples of the ROI Hausdorff distance (when a reference is given).
    """

    scheme: str = "implicit"
    tau: float = 1e3
    tol: float = 1e-8
    max_steps: int = 200
    eps: float = 1e-3
    weights: str = "uniform"
    submesh_rings: int | None = 1
    restrict: bool = True
    roi_rings: int = 0
    anchor: int | None = None
    rescale: bool = False
    initial: str = "faired"
    patch_fairing: str = "harmonic"
    keep_longest_open: bool = False
    samples: int = 2000

    def __post_init__(self):
        check_choices(self, _CHOICES, "inpaint")
        check_positive(self, ("tau", "max_steps", "eps"), "inpaint")
        if not self.tol >= 0:
            raise InputError(f"inpaint parameter tol must be >= 0, got {self.tol}")
        if self.submesh_rings is not None and self.submesh_rings < 1:
            raise InputError(f"inpaint parameter submesh_rings must be >= 1 (or null: the whole mesh), "
                             f"got {self.submesh_rings}")
        for name in ("roi_rings", "samples"):
            if getattr(self, name) < 0:
                raise InputError(f"inpaint parameter {name} must be >= 0, got {getattr(self, name)}")
        if self.anchor is not None and self.submesh_rings is not None:
            raise InputError("inpaint parameter anchor applies to the whole-mesh mode only (submesh_rings: null)")

    def replace(self, **changes) -> InpaintParams:
        """A validated copy with ``changes`` applied (unknown names raise :class:`InputError`)."""
        return load_inpaint_params(self, changes)


def load_inpaint_params(source: str | os.PathLike | Mapping | InpaintParams | None = None,
                        overrides: Mapping | None = None) -> InpaintParams:
    """Parameters from a YAML file, a mapping or a params object (``None``: the defaults), then
    ``overrides``."""
    return load_dataclass(InpaintParams, source, overrides, "inpaint", kinds=_NULLABLE, nullable=set(_NULLABLE))
