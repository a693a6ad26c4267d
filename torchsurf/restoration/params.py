"""Parameters of the ADMM restoration and the named presets (mirrored in ``configs/*.yaml``).

All lengths are in units of the mesh's mean edge length: every mesh is centred and scaled to
a unit mean edge length before the solve and mapped back afterwards, so one preset serves
meshes of any size (the energy is not scale invariant, spec §1.7).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass

from ..config import check_choices, check_positive, parameter_source, typed_fields
from ..errors import InputError

N_SOLVERS = ("cg", "direct")
REFRESH_FROM = ("verts", "normals")
RHO1_LENGTHS = ("previous", "current")


@dataclass(frozen=True)
class RestorationParams:
    """Settings of :func:`~torchsurf.restoration.restore` (normalised units, see module doc).

    Attributes:
        lam: fidelity weight ``lambda``.
        a: concavity of the minimax-concave penalty (threshold ``sqrt(2/a)``).
        eps: ``beta1 = eps * a`` (``eps > 1`` keeps the t-step convex, thesis 2.22).
        beta2: penalty of the ``N = N(V)`` constraint.
        threshold: sharp-edge angle of ``M_E`` in degrees (thesis 2.3).
        refresh_every: recompute ``M_E`` every this many iterations (0: never).
        refresh_from: normals of the refresh, ``"verts"`` (``N(V)``) or ``"normals"`` (ADMM ``N``).
        max_iter, tol: stop rule (2.30): iterations, relative change of the centred vertices.
        gd_steps: gradient steps per V-subproblem.
        armijo_c1, armijo_shrink: sufficient-decrease constant and step reduction factor.
        step_init, step_max: first trial step; later trials start at ``min(2 * last, step_max)``.
        n_solver: N-subproblem solver, ``"cg"`` (warm-started Jacobi CG) or ``"direct"`` (Cholesky).
        cg_rtol, cg_maxiter: CG stopping rule.
        rho1_lengths: edge lengths of ``D`` in the ``rho1`` update: ``"previous"`` (those of the
            N-step) or ``"current"`` (after the V-step).
    """

    lam: float = 0.3
    a: float = 5.0
    eps: float = 1.2
    beta2: float = 30.0
    threshold: float = 30.0
    refresh_every: int = 0
    refresh_from: str = "verts"
    max_iter: int = 200
    tol: float = 1e-6
    gd_steps: int = 3
    armijo_c1: float = 1e-4
    armijo_shrink: float = 0.5
    step_init: float = 1e-2
    step_max: float = 1.0
    n_solver: str = "cg"
    cg_rtol: float = 1e-10
    cg_maxiter: int = 50
    rho1_lengths: str = "previous"

    def __post_init__(self):
        check_positive(self, ("a", "beta2", "step_init", "step_max", "cg_rtol"), "restoration")
        if not self.lam >= 0:
            raise InputError(f"restoration parameter lam must be >= 0, got {self.lam}")
        if not self.eps > 1:
            raise InputError(f"restoration parameter eps must be > 1 (beta1 = eps * a > a), got {self.eps}")
        if not 0 <= self.threshold <= 180:
            raise InputError(f"restoration parameter threshold must be in [0, 180] degrees, got {self.threshold}")
        if not (0 < self.armijo_c1 < 1 and 0 < self.armijo_shrink < 1):
            raise InputError("restoration parameters armijo_c1 and armijo_shrink must lie in (0, 1)")
        for name in ("refresh_every", "max_iter", "gd_steps", "cg_maxiter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "refresh_every" else 1):
                raise InputError(f"restoration parameter {name} must be a positive integer, got {value!r}")
        if not self.tol >= 0:
            raise InputError(f"restoration parameter tol must be >= 0, got {self.tol}")
        check_choices(self, {"n_solver": N_SOLVERS, "refresh_from": REFRESH_FROM, "rho1_lengths": RHO1_LENGTHS},
                      "restoration")

    @property
    def beta1(self) -> float:
        return self.eps * self.a

    def replace(self, **changes) -> RestorationParams:
        """A copy with ``changes`` applied (validated; unknown names raise :class:`InputError`)."""
        return from_mapping({**dataclasses.asdict(self), **changes}, "replace()")


#: Named presets (normalised units). ``configs/<name>.yaml`` holds the same values. The
#: denoising presets were chosen once per noise family on the shared GuidedDenoising pairs
#: (``scripts/reproduce_fig2_7.py``); no per-mesh tuning.
PRESETS: dict[str, dict] = {
    "denoise-gaussian": {"lam": 0.3, "a": 1.5, "eps": 1.2, "beta2": 14.0, "threshold": 20.0, "max_iter": 100},
    "denoise-impulsive": {"lam": 0.3, "a": 0.5, "eps": 1.1, "beta2": 12.0, "threshold": 15.0, "max_iter": 100},
    "fill-holes": {"lam": 1.0, "a": 5.0, "eps": 1.2, "beta2": 30.0, "max_iter": 100},
    "complete": {"lam": 1.0, "a": 5.0, "eps": 1.2, "beta2": 30.0, "max_iter": 100},
}


def from_mapping(values: Mapping, where: str) -> RestorationParams:
    """:class:`RestorationParams` from a dict, naming ``where`` in errors about unknown keys or types."""
    return RestorationParams(**typed_fields(RestorationParams, values, where, "restoration"))


def load_params(source: str | os.PathLike | Mapping | RestorationParams | None = None,
                overrides: Mapping | None = None) -> RestorationParams:
    """Parameters from a preset name, a YAML file, a mapping or a params object, then ``overrides``.

    ``None`` gives the ``"denoise-gaussian"`` preset.
    """
    base, where = parameter_source("denoise-gaussian" if source is None else source, RestorationParams,
                                   "restoration", PRESETS)
    return from_mapping({**base, **(overrides or {})}, where)
