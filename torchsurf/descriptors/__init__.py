"""Local shape descriptors and their decoders (thesis ch. 1 §1.2.3, ch. 3 §3.1-§3.3).

Three encodings of a packed :class:`~torchsurf.Meshes` batch, each computed once on a source
and frozen, and the inverse problems that rebuild positions from them:

========  =========================================  ==========================================
LAP       :func:`laplacian_coordinates` ``L_w V``     :func:`decode_laplacian`: one SPD solve
NCC       :func:`normal_controlled_coordinates`      :func:`decode_ncc`: one factorization,
          ``N_w V`` and the signature ``h``           then solves with ``delta_i = h_i n_i(V)``
MVE       :func:`mean_value_encoding` ``(w, b)``      :func:`decode_mve`: Gauss-Newton + Armijo
========  =========================================  ==========================================

Conventions: float64, packed vertex ids, sparse COO operators (block-diagonal over the batch),
``L_w = I - W`` with ``W`` row-stochastic. Every decode minimises
``1/2 |descriptor residual|^2 + mu/2 |S V - v̄|^2`` with Dirichlet vertices eliminated
(:class:`SoftConstraints` documents the thesis' ``lambda -> mu`` conventions). Invariance
(Figs. 3.2-3.3): ``L_w``, ``N_w``, ``w``, ``b`` are invariant under similarities, the ``delta``
are translation invariant and rotation/scale equivariant, and the MVE decoder is similarity
equivariant, ``F(sRV + t) = sR F(V) + t`` (not for reflections).
"""

from .constraints import SoftConstraints
from .decode import DecodeResult, NCCScheme, decode_laplacian, decode_ncc
from .gauss_newton import GaussNewtonScheme, decode_mve
from .laplacian_coords import LaplacianCoordinates, laplacian_coordinates
from .mve import (
    MeanValueEncoding,
    mean_value_encoding,
    mve_decoder,
    mve_jacobian,
    mve_residual,
    mve_residual_vjp,
    mve_ring_jacobian,
)
from .ncc import NormalControlledCoordinates, normal_controlled_coordinates
from .rings import PaddedRings

__all__ = [
    "DecodeResult",
    "GaussNewtonScheme",
    "LaplacianCoordinates",
    "MeanValueEncoding",
    "NCCScheme",
    "NormalControlledCoordinates",
    "PaddedRings",
    "SoftConstraints",
    "decode_laplacian",
    "decode_mve",
    "decode_ncc",
    "laplacian_coordinates",
    "mean_value_encoding",
    "mve_decoder",
    "mve_jacobian",
    "mve_residual",
    "mve_residual_vjp",
    "mve_ring_jacobian",
    "normal_controlled_coordinates",
]
