"""Parameters of mesh cloning (thesis Algorithm 5, spec §1 and §3 defaults), mirrored in
``configs/clone.yaml``."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

from ..config import check_choices, check_positive, load_dataclass
from ..errors import InputError
from ..osmosis.graph import GRAPH_SCHEMES
from ..texture.param import PARAM_WEIGHTS
from .clone_align import CENTERS
from .clone_fields import OFFSETS

BOUNDARIES = ("dirichlet", "neumann")
GRAPH_WEIGHTS = ("uniform", "cotan", "kernel")
PAIR_RULES = ("direction", "first")
_OPTIONAL = {"roi_pair": list, "patch_pair": list, "sigma": float, "direction": list}
_CHOICES = {"boundary": BOUNDARIES, "weights": GRAPH_WEIGHTS, "scheme": GRAPH_SCHEMES, "param_weights": PARAM_WEIGHTS,
            "offset": OFFSETS, "center": CENTERS, "pairs": PAIR_RULES}


@dataclass(frozen=True)
class CloneParams:
    """Settings of :func:`~torchsurf.meshosmosis.clone_mesh`.

    Attributes:
        n_ext, n_tr: widths in BFS rings of ``Omega_Ext`` and ``Omega_Tr`` (both >= 1, (7.9)).
        boundary: ``"dirichlet"`` (default: ``dOmega`` fixed to ``u_ROI``, so the seam is closed
            exactly) or ``"neumann"`` (the thesis's no-flux evolution; mass conservation lets
            ``dROI`` drift by ``(c - 1)(V - m)``, reported as ``seam_gap``).
        tau, scheme, tol, max_steps: the evolution (implicit, stop rule (7.14)).
        weights: graph weights on ``C_Omega``: ``"uniform"`` (default; robust on its slivers),
            ``"cotan"`` (clamped >= 0) or ``"kernel"`` (``exp(-|e|² / sigma²)``), computed
            once on the initial geometry ``u0 + m``.
        sigma: kernel width (``None``: the mean edge length).
        param_weights: S2 weights: ``"cotan"`` (falls back to mean-value on a flip),
            ``"mean_value"`` or ``"uniform"``.
        offset: positivity offset (7.10): ``"min"`` (``m = min - eps * range``), ``"auto"``
            (``m_c = 0`` on positive axes) or ``"none"``.
        eps: ``epsilon`` of the offset, relative to the largest axis extent of the inputs.
            Default 1 (not the spec's 1e-3): the steady state on Int is ``c' u_P`` for a
            per-axis factor ``c'`` set across Tr, i.e. the patch scaled about ``m``; a margin of
            the data range keeps ``c'`` near 1 (osmosis then behaves like Poisson cloning),
            while 1e-3 let a flat ROI amplify a cloned bump 5.6-fold (1.003 at ``eps = 1``).
        align: run S1 (scale, rotate, centre the patch); ``False`` keeps the patch as placed.
        center: S1 centre of mass: ``"mean"`` (vertex mean) or ``"area"`` (area-weighted).
        roi_pair, patch_pair: ``(v1, v2)``, adjacent boundary vertices (ids of the target /
            source mesh) that S1 aligns and where S2 starts the boundary walk; ``None``: by
            ``pairs``.
        pairs: default pairs: ``"direction"`` (``v1`` the boundary vertex furthest along
            ``direction`` from the patch's vertex mean, ``v2`` its successor in face order) or
            ``"first"`` (the smallest boundary id and its successor).
        direction: (x, y, z) for ``pairs="direction"``; ``None``: per patch, the coordinate
            axis most orthogonal to its mean normal.
        merge_tol: S3 barycentric tolerance for "on an edge" / "on a vertex".
    """

    n_ext: int = 2
    n_tr: int = 3
    boundary: str = "dirichlet"
    tau: float = 1e3
    scheme: str = "implicit"
    tol: float = 1e-8
    max_steps: int = 200
    weights: str = "uniform"
    sigma: float | None = None
    param_weights: str = "cotan"
    offset: str = "min"
    eps: float = 1.0
    align: bool = True
    center: str = "mean"
    roi_pair: list | None = None
    patch_pair: list | None = None
    pairs: str = "direction"
    direction: list | None = None
    merge_tol: float = 1e-12

    def __post_init__(self):
        check_choices(self, _CHOICES, "clone")
        check_positive(self, ("tau", "eps", "merge_tol"), "clone")
        for name in ("n_ext", "n_tr", "max_steps"):
            if getattr(self, name) < 1:
                raise InputError(f"clone parameter {name} must be >= 1, got {getattr(self, name)}")
        if self.tol < 0:
            raise InputError(f"clone parameter tol must be >= 0, got {self.tol}")
        for name in ("roi_pair", "patch_pair"):
            pair = getattr(self, name)
            if pair is not None and (len(pair) != 2 or not all(isinstance(v, int) for v in pair)):
                raise InputError(f"clone parameter {name} must be two vertex ids, got {pair!r}")
        if self.direction is not None and len(self.direction) != 3:
            raise InputError(f"clone parameter direction must be three coordinates, got {self.direction!r}")

    def replace(self, **changes) -> CloneParams:
        """A validated copy with ``changes`` applied."""
        return load_clone_params(self, changes)


def load_clone_params(source: str | os.PathLike | Mapping | CloneParams | None = None,
                      overrides: Mapping | None = None) -> CloneParams:
    """Parameters from a YAML file, a mapping or a params object (``None``: the defaults), then
    ``overrides``."""
    return load_dataclass(CloneParams, source, overrides, "clone", kinds=_OPTIONAL, nullable=set(_OPTIONAL))
