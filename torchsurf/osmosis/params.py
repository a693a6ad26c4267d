"""Parameters of the osmosis applications and the named presets (mirrored in
``configs/osmosis-*.yaml``).

The defaults are the authors' (spec §5): semi-implicit, ``tau = 1e3``, ``T = 1e4`` (11 steps),
``g = 1 / (|s| + 1e-7)``, offset 0.01 for shadow / spot-light removal; compact data uses offset
1 and per-image ``tau, T, eps`` (the presets take the fry2000 values). Its presets grow the edge set
by 2 pixels (the symmetric ``ones(3)``): with the authors' ``"first"`` edge rule an edge keeps its
drift only if its upper / left pixel is on the edge set, so a one-sided edge set (Canny marks one
side of a jump) must cover both sides of the jump.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass

from ..config import check_choices, check_positive, parameter_source, typed_fields
from ..errors import InputError
from .drift import EDGE_RULES
from .grid import BOUNDARIES
from .nonlinear import G_FORMS
from .schemes import SOLVERS, STOP_RULES

MODELS = ("linear", "nonlinear")
SCHEMES = ("semi-implicit", "explicit")
_CHOICES = {"model": MODELS, "scheme": SCHEMES, "stop": STOP_RULES, "g_form": G_FORMS,
            "boundary": BOUNDARIES, "edge_rule": EDGE_RULES, "solver": SOLVERS}


@dataclass(frozen=True)
class OsmosisParams:
    """Settings of :func:`~torchsurf.osmosis.remove_shadow` and
    :func:`~torchsurf.osmosis.compact_representation`.

    Attributes:
        model: ``"nonlinear"`` (thesis ch. 6) or ``"linear"`` (Vogel et al. 2013).
        scheme: ``"semi-implicit"`` or ``"explicit"`` (the latter checks its stability bound).
        tau, T: time step and final time; at most ``round(T / tau) + 1`` steps (the authors'
            ``t = 0:tau:T``).
        stop, tol: stopping rule (``"steps"``, ``"mse"``, ``"change"``, ``"relative"``, see
            :mod:`~torchsurf.osmosis.schemes`) and its threshold (unused by ``"steps"``).
        eps, p, g_form: diffusivity of the non-linear model.
        boundary: central differences at the border, ``"rc_zero"`` or ``"replicate"``.
        edge_rule: which grid edges keep the drift (``"first"``, ``"both"``, ``"any"``).
        offset: added to the data in ``[0, 1]`` before the evolution, removed after it.
        thickening: grow the application's mask set -- the drift-free band (removal) or the edge
            set (compact data) -- by this many pixels with a square ``(|N|+1)``-wide element as
            MATLAB's ``ones(N+1)``; negative values shrink it.
        h: grid spacing.
        solver, krylov_rtol, krylov_maxiter: semi-implicit linear solver (``"auto"``: SuperLU,
            or PARDISO / AMG on large images when installed; see
            :mod:`~torchsurf.osmosis.schemes`) and the tolerance and iteration limit of its
            Krylov solvers (AMG, BiCGStab).
        canny_sigma, canny_high_quantile, canny_low_ratio: the edge detector of compact data when
            no edge mask is given (MATLAB-like automatic thresholds: high = quantile of the
            gradient magnitude, low = ratio * high).
    """

    model: str = "nonlinear"
    scheme: str = "semi-implicit"
    tau: float = 1000.0
    T: float = 10000.0
    stop: str = "steps"
    tol: float = 0.0
    eps: float = 1e-7
    p: float = 1.0
    g_form: str = "rc"
    boundary: str = "rc_zero"
    edge_rule: str = "first"
    offset: float = 0.01
    thickening: int = 0
    h: float = 1.0
    solver: str = "auto"
    krylov_rtol: float = 1e-10
    krylov_maxiter: int = 5000
    canny_sigma: float = 1.4142135623730951
    canny_high_quantile: float = 0.7
    canny_low_ratio: float = 0.4

    def __post_init__(self):
        check_choices(self, _CHOICES, "osmosis")
        check_positive(self, ("tau", "T", "eps", "h", "krylov_rtol", "canny_sigma"), "osmosis")
        if not 1.0 <= self.p < 2.0:
            raise InputError(f"osmosis parameter p must lie in [1, 2), got {self.p}")
        if not self.tol >= 0 or not self.offset >= 0:
            raise InputError("osmosis parameters tol and offset must be >= 0")
        if not 0 < self.canny_high_quantile < 1 or not 0 < self.canny_low_ratio < 1:
            raise InputError("osmosis parameters canny_high_quantile and canny_low_ratio must lie in (0, 1)")
        if isinstance(self.krylov_maxiter, bool) or self.krylov_maxiter < 1:
            raise InputError(f"osmosis parameter krylov_maxiter must be a positive integer, got {self.krylov_maxiter!r}")

    @property
    def max_steps(self) -> int:
        """``round(T / tau) + 1``, the authors' step count for ``t = 0:tau:T``."""
        return round(self.T / self.tau) + 1

    def replace(self, **changes) -> OsmosisParams:
        """A copy with ``changes`` applied (validated; unknown names raise :class:`InputError`)."""
        return from_mapping({**dataclasses.asdict(self), **changes}, "replace()")


#: Named presets; ``configs/osmosis-<name>.yaml`` holds the same values.
PRESETS: dict[str, dict] = {
    "shadow": {"model": "nonlinear", "tau": 1000.0, "T": 10000.0, "eps": 1e-7, "offset": 0.01},
    "shadow-linear": {"model": "linear", "tau": 1000.0, "T": 10000.0, "offset": 0.01},
    "compact": {"model": "nonlinear", "tau": 10.0, "T": 140.0, "eps": 1e-4, "offset": 1.0, "thickening": 2},
    "compact-linear": {"model": "linear", "tau": 100.0, "T": 17000.0, "offset": 1.0, "thickening": 2},
}


def from_mapping(values: Mapping, where: str) -> OsmosisParams:
    """:class:`OsmosisParams` from a dict, naming ``where`` in errors about unknown keys or types."""
    return OsmosisParams(**typed_fields(OsmosisParams, values, where, "osmosis"))


def load_params(source: str | os.PathLike | Mapping | OsmosisParams | None = None,
                overrides: Mapping | None = None) -> OsmosisParams:
    """Parameters from a preset name, a YAML file, a mapping or a params object, then ``overrides``.

    ``None`` gives the ``"shadow"`` preset.
    """
    base, where = parameter_source("shadow" if source is None else source, OsmosisParams, "osmosis", PRESETS)
    return from_mapping({**base, **(overrides or {})}, where)


_NAME = re.compile(r"_edge(?P<edge>-?\d+)_p(?P<p>[\d.]+)_(?P<kind>gSI|linSI)_tau(?P<tau>[\d.e+-]+)"
                   r"_T(?P<T>[\d.e+-]+)_eps(?P<eps>[\d.e+-]+)\.png$")


def from_output_name(filename: str, offset: float) -> OsmosisParams:
    """The parameters encoded in one of the authors' output names,
    ``<case>_edge<N>_p<p>_<gSI|linSI>_tau<tau>_T<T>_eps<eps>.png`` (``edge`` = mask thickening,
    ``gSI`` / ``linSI`` = non-linear / linear semi-implicit), with the data ``offset`` (0.01 for
    removal, 1 for compact data; not in the name).

    Raises:
        InputError: the name does not follow that pattern.
    """
    m = _NAME.search(filename)
    if m is None:
        raise InputError(f"{filename}: not an osmosis output name (<case>_edgeN_pP_gSI|linSI_tauX_TY_epsZ.png)")
    return OsmosisParams(model="nonlinear" if m["kind"] == "gSI" else "linear", tau=float(m["tau"]),
                         T=float(m["T"]), eps=float(m["eps"]), p=float(m["p"]), offset=offset,
                         thickening=int(m["edge"]))
