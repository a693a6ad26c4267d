"""Parameters of the geometric texture transfer (spec §6.4), mirrored in ``configs/transfer.yaml``.

Model-dependent values left ``None`` take the thesis defaults of :data:`MODEL_DEFAULTS`
(``lambda = 10`` for LAP/NCC and 1 for MVE, ``tol = 1e-4``, ``max_iter`` 50 / 100). The penalty
of the soft constraints is ``mu/2 ||S V - v̄||²`` with (spec §4.2) ``mu = lambda²`` for LAP/NCC
and ``mu = 2 lambda`` for MVE (``penalty_convention="thesis"``), or ``mu = lam`` (``"mu"``).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass

from ..config import check_choices, parameter_source, typed_fields
from ..descriptors.gauss_newton import GN_SOLVERS
from ..descriptors.mve import JACOBIANS
from ..errors import InputError
from .boundary import REFINE_RULES
from .param import PARAM_WEIGHTS

MODELS = ("lap", "ncc", "mve")
#: thesis defaults per model (spec §6.4); LAP is one linear solve and has no iteration settings
MODEL_DEFAULTS = {"lap": {"lam": 10.0}, "ncc": {"lam": 10.0, "tol": 1e-4, "max_iter": 50},
                  "mve": {"lam": 1.0, "tol": 1e-4, "max_iter": 100}}
CONVENTIONS = ("thesis", "mu")
LAP_WEIGHTS = ("cotan", "uniform", "mean_value", "scale_umbrella", "kernel")
BOUNDARY_ROWS = ("drop", "keep")
INITS = ("texture", "ncc")
_OPTIONAL = {"lam": float, "tol": float, "max_iter": int, "start_point": list}
_CHOICES = {"model": MODELS, "penalty_convention": CONVENTIONS, "refine": REFINE_RULES,
            "param_weights": PARAM_WEIGHTS, "lap_weights": LAP_WEIGHTS, "boundary_rows": BOUNDARY_ROWS,
            "jacobian": JACOBIANS, "init": INITS, "gn_solver": GN_SOLVERS}


@dataclass(frozen=True)
class TransferParams:
    """Settings of :func:`~torchsurf.texture.transfer`.

    Attributes:
        model: ``"lap"``, ``"ncc"`` or ``"mve"`` (thesis (3.9)-(3.11)).
        rate: ``r``, percent of the interior vertices of ``P`` drawn as soft constraints.
        lam: ``lambda`` (``None``: the model's thesis default); see ``penalty_convention``.
        penalty_convention: ``"thesis"`` (``mu = lambda²`` LAP/NCC, ``2 lambda`` MVE) or ``"mu"``
            (``mu = lam``).
        seed: seed of the constraint draw and of ``start_offset="random"``.
        start_offset: ``b_S[0]`` goes to refined ``b_P[start_offset]``: an int, ``"random"`` or
            ``"nearest"`` (to ``start_point``).
        start_point: (x, y, z) for ``start_offset="nearest"``.
        refine: how inserted ``b_P`` points are spread: ``"length"`` or ``"equal_per_edge"``.
        param_weights: Tutte weights of both disk maps: ``"mean_value"``, ``"cotan"``, ``"uniform"``.
        lap_weights: Laplacian weights of GTT-LAP.
        boundary_rows: Dirichlet rows of LAP: ``"drop"`` or ``"keep"`` (spec §6.1).
        tol, max_iter: stop rule (3.28) of NCC / MVE (``None``: model default).
        jacobian: MVE Gauss-Newton Jacobian: ``"frozen_normal"``, ``"exact"``, ``"block_diagonal"``.
        armijo_c: MVE sufficient-decrease constant.
        gn_solver: MVE Gauss-Newton systems: ``"pcg"`` (CG preconditioned by one factorization of
            the mean-value part) or ``"direct"`` (a factorization per iteration, as the thesis).
        init: MVE start ``V^(0)``: ``"texture"`` (the scaled texture, boundary on ``b_P``) or
            ``"ncc"`` (the GTT-NCC solution).
        amplitude: height of a white pixel, in pixel spacings, for image / ``.npy`` textures read
            by the command line.
    """

    model: str = "ncc"
    rate: float = 20.0
    lam: float | None = None
    penalty_convention: str = "thesis"
    seed: int = 0
    start_offset: int | str = "random"
    start_point: list | None = None
    refine: str = "length"
    param_weights: str = "mean_value"
    lap_weights: str = "cotan"
    boundary_rows: str = "drop"
    tol: float | None = None
    max_iter: int | None = None
    jacobian: str = "frozen_normal"
    armijo_c: float = 1e-4
    gn_solver: str = "pcg"
    init: str = "texture"
    amplitude: float = 1.0

    def __post_init__(self):
        check_choices(self, _CHOICES, "transfer")
        if not 0 <= self.rate <= 100:
            raise InputError(f"transfer parameter rate must be a percentage in [0, 100], got {self.rate}")
        if self.lam is not None and not self.lam > 0:
            raise InputError(f"transfer parameter lam must be > 0, got {self.lam}")
        if self.tol is not None and not self.tol >= 0:
            raise InputError(f"transfer parameter tol must be >= 0, got {self.tol}")
        if self.max_iter is not None and (isinstance(self.max_iter, bool) or self.max_iter < 1):
            raise InputError(f"transfer parameter max_iter must be a positive integer, got {self.max_iter!r}")
        if not 0 < self.armijo_c < 1:
            raise InputError(f"transfer parameter armijo_c must lie in (0, 1), got {self.armijo_c}")
        if not isinstance(self.start_offset, int) and self.start_offset not in ("random", "nearest"):
            raise InputError(f"transfer parameter start_offset must be an int, 'random' or 'nearest', "
                             f"got {self.start_offset!r}")
        if self.start_point is not None and len(self.start_point) != 3:
            raise InputError(f"transfer parameter start_point must be three coordinates, got {self.start_point!r}")

    @property
    def lam_value(self) -> float:
        """``lambda``, the model default when ``lam`` is ``None``."""
        return MODEL_DEFAULTS[self.model]["lam"] if self.lam is None else self.lam

    @property
    def mu(self) -> float:
        """The penalty weight ``mu`` of ``mu/2 ||S V - v̄||²`` (spec §4.2)."""
        lam = self.lam_value
        if self.penalty_convention == "mu":
            return lam
        return 2.0 * lam if self.model == "mve" else lam * lam

    @property
    def tol_value(self) -> float:
        return self.tol if self.tol is not None else MODEL_DEFAULTS[self.model].get("tol", 0.0)

    @property
    def max_iter_value(self) -> int:
        return self.max_iter if self.max_iter is not None else MODEL_DEFAULTS[self.model].get("max_iter", 1)

    def replace(self, **changes) -> TransferParams:
        """A validated copy with ``changes`` applied (unknown names raise :class:`InputError`)."""
        return from_mapping({**dataclasses.asdict(self), **changes}, "replace()")


def from_mapping(values: Mapping, where: str) -> TransferParams:
    """:class:`TransferParams` from a flat dict, naming ``where`` in errors."""
    kinds = {**_OPTIONAL, "start_offset": (int, str)}
    return TransferParams(**typed_fields(TransferParams, values, where, "transfer", kinds, nullable=set(_OPTIONAL)))


def load_transfer_params(source: str | os.PathLike | Mapping | TransferParams | None = None,
                         overrides: Mapping | None = None) -> TransferParams:
    """Parameters from a YAML file, a mapping or a params object (``None``: the defaults), then
    ``overrides``. A mapping may hold sections ``lap:``, ``ncc:``, ``mve:`` whose values apply
    only when that model is selected (after the top-level values, before ``overrides``)."""
    base, where = ({}, "defaults") if source is None else parameter_source(source, TransferParams, "transfer")
    overrides, base = dict(overrides or {}), dict(base)
    sections = {m: base.pop(m, None) or {} for m in MODELS}
    model = overrides.get("model", base.get("model", TransferParams.model))
    section = sections.get(model, {})
    if not isinstance(section, Mapping):
        raise InputError(f"{where}: section {model!r} must be a mapping, got {type(section).__name__}")
    return from_mapping({**base, **section, **overrides}, where)
