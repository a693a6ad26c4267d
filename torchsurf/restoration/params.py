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
STOP_RULES = ("change", "energy")
POSITIVE_INTS = ("max_iter", "gd_steps", "cg_maxiter", "energy_window")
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
        smooth_weight: weight ``w`` of the quadratic term on the smooth edges,
            ``(1 - M_E) w |DN|²`` (the thesis's eq. 2.4 has ``w = 1`` in its units; in units of
            the mean edge length, where small normal jumps cost far more under the penalty
            ``phi`` than squared, a larger ``w`` smooths the smooth parts as firmly).
        refresh_every: recompute ``M_E`` every this many iterations (0: never).
        refresh_from: normals of the refresh, ``"verts"`` (``N(V)``) or ``"normals"`` (ADMM ``N``).
        max_iter, tol: at most ``max_iter`` iterations; a mesh stops (converged) once its
            residual is below ``tol``.
        stop_rule: the residual: ``"change"``, the relative change of the centred vertices
            (thesis 2.30), or ``"energy"``, the relative fall of ``J`` per iteration over the last
            ``energy_window`` iterations, ``|J_{k-w} - J_k| / (w |J_k|)`` (1 until ``w`` are done),
            which cannot stop while the energy still falls steadily.
        gd_steps: gradient steps per V-subproblem.
        armijo_c1, armijo_shrink: sufficient-decrease constant and step reduction factor.
        step_init, step_max: first trial step; later trials start at ``min(2 * last, step_max)``.
        n_solver: N-subproblem solver, ``"cg"`` (warm-started Jacobi CG) or ``"direct"`` (Cholesky).
        cg_rtol, cg_maxiter: CG stopping rule.
        rho1_lengths: edge lengths of ``D`` in the ``rho1`` update: ``"previous"`` (those of the
            N-step) or ``"current"`` (after the V-step).
        feature_guidance: take ``M_E`` from a guidance field instead of the noisy normals: the
            edges within ``guidance_rings`` rings of a crease of the bilaterally filtered normals
            (:func:`~torchsurf.restoration.guidance.feature_gate`) are sharp, all others
            smooth. The noisy test marks most edges of a noisy mesh sharp, so smooth parts
            come out faceted; the filtered field is smooth there and keeps the creases.
        guidance_ratio: the filtered field's crease angle as a fraction of ``threshold``
            (filtering rounds creases, so their angle there is smaller).
        guidance_rings: width of the sharp band around a guidance crease, in vertex rings.
        safeguard: after the run, keep a mesh's input instead of its result when the result has
            more faces folded against the input's Taubin-smoothed normals than the input has, by
            more than ``fold_margin`` (a share of the faces), or ends at a higher energy ``J``
            than it started: a denoised mesh is never worse than its input on these terms.
    """

    lam: float = 0.3
    a: float = 5.0
    eps: float = 1.2
    beta2: float = 30.0
    threshold: float = 30.0
    smooth_weight: float = 1.0
    refresh_every: int = 0
    refresh_from: str = "verts"
    max_iter: int = 200
    tol: float = 1e-6
    stop_rule: str = "change"
    energy_window: int = 10
    gd_steps: int = 3
    armijo_c1: float = 1e-4
    armijo_shrink: float = 0.5
    step_init: float = 1e-2
    step_max: float = 1.0
    n_solver: str = "cg"
    cg_rtol: float = 1e-10
    cg_maxiter: int = 50
    rho1_lengths: str = "previous"
    feature_guidance: bool = False
    guidance_ratio: float = 1.0
    guidance_rings: int = 1
    safeguard: bool = False
    fold_margin: float = 0.005

    def __post_init__(self):
        check_positive(self, ("a", "beta2", "step_init", "step_max", "cg_rtol", "smooth_weight", "guidance_ratio"),
                       "restoration")
        if not self.lam >= 0:
            raise InputError(f"restoration parameter lam must be >= 0, got {self.lam}")
        if not self.eps > 1:
            raise InputError(f"restoration parameter eps must be > 1 (beta1 = eps * a > a), got {self.eps}")
        if not 0 <= self.threshold <= 180:
            raise InputError(f"restoration parameter threshold must be in [0, 180] degrees, got {self.threshold}")
        if not (0 < self.armijo_c1 < 1 and 0 < self.armijo_shrink < 1):
            raise InputError("restoration parameters armijo_c1 and armijo_shrink must lie in (0, 1)")
        for name in ("refresh_every", "max_iter", "gd_steps", "cg_maxiter", "energy_window", "guidance_rings"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (1 if name in POSITIVE_INTS else 0):
                raise InputError(f"restoration parameter {name} must be a positive integer, got {value!r}")
        if not 0 <= self.fold_margin < 1:
            raise InputError(f"restoration parameter fold_margin must lie in [0, 1), got {self.fold_margin}")
        if not self.tol >= 0:
            raise InputError(f"restoration parameter tol must be >= 0, got {self.tol}")
        check_choices(self, {"n_solver": N_SOLVERS, "refresh_from": REFRESH_FROM, "rho1_lengths": RHO1_LENGTHS,
                             "stop_rule": STOP_RULES},
                      "restoration")

    @property
    def beta1(self) -> float:
        return self.eps * self.a

    def replace(self, **changes) -> RestorationParams:
        """A copy with ``changes`` applied (validated; unknown names raise :class:`InputError`)."""
        return from_mapping({**dataclasses.asdict(self), **changes}, "replace()")


#: Named presets (normalised units). ``configs/<name>.yaml`` holds the same values. The two
#: denoising presets share every constant but the noise family's ``a``, ``eps`` and ``beta2``;
#: the shared constants (guidance, smooth weight, threshold, safeguard, stop rule) were chosen
#: by leave-one-out over the shared GuidedDenoising pairs and 15 meshes made in code
#: (``scripts/reproduce_fig2_7.py --leave-one-out``); no per-mesh tuning.
_DENOISE = {"threshold": 15.0, "max_iter": 100, "tol": 1e-4, "stop_rule": "energy", "feature_guidance": True,
            "guidance_ratio": 1.0, "guidance_rings": 2, "smooth_weight": 3.0, "safeguard": True}
PRESETS: dict[str, dict] = {
    "denoise-gaussian": {"lam": 0.3, "a": 1.5, "eps": 1.2, "beta2": 14.0, **_DENOISE},
    "denoise-impulsive": {"lam": 0.3, "a": 0.5, "eps": 1.1, "beta2": 12.0, **_DENOISE},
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
