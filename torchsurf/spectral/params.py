"""Parameters of the p-eigensolvers and of p-spectral segmentation, and the named presets
(``configs/segment.yaml`` holds the ``"segment"`` preset)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

from ..config import check_choices, check_positive, parameter_source, typed_fields
from ..errors import InputError
from ..ops.graphs import MESH_WEIGHTS
from .admm import EDGE_PENALTIES
from .nodal import check_period
from .pgd import PRECONDITIONERS

METHODS = ("admm", "pgd")
INITS = ("random", "continuation", "p2")


@dataclass(frozen=True)
class SpectralParams:
    """Settings of :func:`~torchsurf.spectral.p_eigenpairs` and :func:`~torchsurf.spectral.segment`.

    Attributes:
        method: ``"admm"`` (M-ADMM, Algorithm 4) or ``"pgd"`` (M-PGD, Algorithm 2).
        tol, max_iter: stop rule per eigenvector (relative change (4.49); M-ADMM also the
            primal residual, and with residual balancing only once the penalty has settled).
            Thesis caps: 1e4 (M-ADMM), 5e5 (M-PGD); Tol not given.
        seed: seed of the Gaussian starts (eigenvector ``j`` uses ``seed + j``).
        init: ``"random"`` (Gaussian starts, the thesis) or ``"continuation"`` (from ``p = 2``
            down to ``p`` in steps of ``continuation_step``, intermediate levels capped at
            ``continuation_iter`` iterations; spec §7.6) or ``"p2"`` (eigenvector ``j`` starts from
            ``psi_p`` of the ``p = 2`` eigenvectors, the exact ones of ``D - W``; not in the thesis).
        n_starts: with ``"p2"`` or ``"continuation"``, eigenvector ``j`` runs from the ``n_starts``
            starts ``psi_p(f_j), ..., psi_p(f_{j+n_starts-1})`` of the previous level (``p = 2``
            for ``"p2"``) side by side and keeps the lowest ``R_p`` (not in the thesis; the
            incremental problem (4.29) has several local minimisers).
        alpha: M-PGD step (the thesis hand-tunes it in ``[1e-4, 1e-1]``).
        line_search: M-PGD Armijo backtracking (off in the thesis).
        precondition: M-PGD preconditioner, ``"none"``, ``"degree"`` (diagonal) or ``"laplacian"``
            (the ``p = 2`` Laplacian, factorised once); not in the thesis.
        renormalize: M-PGD rescales ``t`` to ``||t||_q = 1`` every step.
        beta: M-ADMM penalty (thesis 5).
        restart: M-ADMM restarts a graph whose ``g1`` flips to the antipode (a sign-flip cycle
            of the non-convex splitting; not in the thesis, see :mod:`~torchsurf.spectral.admm`).
        edge_penalty: M-ADMM penalty per edge, ``"fixed"`` (``beta`` everywhere, the thesis) or
            ``"adaptive"`` (raised where an edge's residual stays far above its graph's median,
            which breaks the cycle at nodal vertices for p in (1.5, 2); not in the thesis, see
            :mod:`~torchsurf.spectral.admm`).
        relaxation: M-ADMM over-relaxation factor in ``(0, 2)`` (1: the thesis; 1.6 about halves
            the iterations on the square, see :mod:`~torchsurf.spectral.admm`).
        nodal_every: both schemes, every ``nodal_every`` iterations a coordinate step on ``R_p``
            at the vertices that ``t = psi_p(f)`` pins near ``f = 0`` (0: off, the thesis; see
            :mod:`~torchsurf.spectral.nodal`).
        residual_balancing: M-ADMM scales each graph's penalties to keep its primal and dual
            residuals within 10x (off: the thesis's fixed ``beta``; on meshes much finer than the
            thesis's 225-vertex square ``beta = 5`` is far too large, see :mod:`~torchsurf.spectral.admm`).
        sq_alpha, sq_tol, sq_max_iter: Sq-GPM (q-sphere projection) step and stop rule.
        p: exponent of the segmentation eigenvectors.
        k: number of segments.
        n_eigs: eigenvectors ``f^(2..n_eigs)`` of the embedding (``None``: ``k``).
        weights: mesh graph weights (:func:`~torchsurf.ops.mesh_graph`).
        kmeans_restarts, kmeans_iter: k-means (k-means++ seeding) on the embedding.
    """

    method: str = "admm"
    tol: float = 1e-8
    max_iter: int = 10000
    seed: int = 0
    init: str = "random"
    continuation_step: float = 0.1
    continuation_iter: int = 300
    n_starts: int = 1
    alpha: float = 0.05
    line_search: bool = False
    precondition: str = "none"
    renormalize: bool = False
    beta: float = 5.0
    restart: bool = True
    edge_penalty: str = "fixed"
    relaxation: float = 1.0
    nodal_every: int = 0
    residual_balancing: bool = False
    sq_alpha: float = 1.0
    sq_tol: float = 1e-12
    sq_max_iter: int = 100
    p: float = 1.2
    k: int = 2
    n_eigs: int | None = None
    weights: str = "uniform"
    kmeans_restarts: int = 10
    kmeans_iter: int = 100

    def __post_init__(self):
        check_choices(self, {"method": METHODS, "init": INITS, "precondition": PRECONDITIONERS,
                             "edge_penalty": EDGE_PENALTIES,
                             "weights": MESH_WEIGHTS}, "spectral")
        check_positive(self, ("alpha", "beta", "sq_alpha", "sq_tol", "continuation_step"), "spectral")
        if not 0 < self.relaxation < 2:
            raise InputError(f"spectral parameter relaxation must lie in (0, 2), got {self.relaxation}")
        if not self.tol >= 0:
            raise InputError(f"spectral parameter tol must be >= 0, got {self.tol}")
        check_period(self.nodal_every, "spectral parameter")
        if not self.p > 1:
            raise InputError(f"spectral parameter p must be > 1, got {self.p}")
        for name in ("max_iter", "continuation_iter", "n_starts", "sq_max_iter", "k", "kmeans_restarts", "kmeans_iter"):
            if getattr(self, name) < 1:
                raise InputError(f"spectral parameter {name} must be >= 1, got {getattr(self, name)}")
        if self.k < 2:
            raise InputError(f"spectral parameter k (segments) must be >= 2, got {self.k}")
        if self.n_eigs is not None and self.n_eigs < 2:
            raise InputError(f"spectral parameter n_eigs must be >= 2 or null, got {self.n_eigs}")

    @property
    def embedding_size(self) -> int:
        """Number of eigenpairs computed for segmentation, the constant included."""
        return self.k if self.n_eigs is None else self.n_eigs

    def replace(self, **changes) -> SpectralParams:
        """A copy with ``changes`` applied (validated)."""
        return load_params(self, changes)


#: Named presets; ``configs/segment.yaml`` equals ``PRESETS["segment"]``.
PRESETS: dict[str, dict] = {
    "segment": {"method": "admm", "p": 1.2, "k": 2, "weights": "cotan", "init": "continuation",
                "continuation_step": 0.4, "continuation_iter": 100, "tol": 1e-6, "max_iter": 200,
                "beta": 5.0, "residual_balancing": True, "relaxation": 1.6, "alpha": 1.0, "line_search": True,
                "renormalize": True, "seed": 0},
}


def load_params(source: str | os.PathLike | Mapping | SpectralParams | None = None,
                overrides: Mapping | None = None) -> SpectralParams:
    """Parameters from a preset name, a YAML file, a mapping or a params object (``None``: the
    defaults), then ``overrides``."""
    if source is None:
        base, where = {}, "params"
    else:
        base, where = parameter_source(source, SpectralParams, "spectral", PRESETS)
    values = {**base, **(overrides or {})}
    return SpectralParams(**typed_fields(SpectralParams, values, where, "spectral", kinds={"n_eigs": int},
                                         nullable=("n_eigs",)))
