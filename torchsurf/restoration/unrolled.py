"""Denoising as a differentiable layer: a fixed number of unrolled ADMM iterations.

:func:`unrolled_denoise` runs the ADMM of :mod:`torchsurf.restoration.admm` for exactly
``n_iter`` iterations (no stopping rule, so every input goes through the same map) and returns
the denoised vertices with their autograd graph, for losses on them to be back-propagated to the
noisy vertices and to the fidelity weight ``lam``. :class:`DenoiseLayer` wraps it as an
``nn.Module`` with a learnable ``log(lam)``.

Which gradients, and how exact:

* **unrolled, exact**: back-propagation runs through the centring and scaling, the t-step
  (linear shrink and firm thresholding), the normal renormalisation, each gradient step of
  the V-step and the multiplier updates of every iteration, with ``D``'s edge lengths
  depending on the vertices. The V-step's inner gradient is taken by ``torch.func.grad``
  and stays differentiable, so its backward uses second derivatives of ``J_V``.
* **adjoint**: the N-step's SPD solve is the direct (Cholesky) solve of
  :func:`torchsurf.linalg.solve`, whose backward is one more solve with the cached factor
  and gives the exact gradient w.r.t. the right-hand side and the matrix entries. The
  N-step is therefore always direct here (``n_solver`` is set to ``"direct"``).
* **locally constant (no gradient)**: the sharp-edge mask ``M_E`` (an angle test on the
  input), the branch of the firm threshold (zero / shrink / identity) and the Armijo step
  sizes (chosen on detached values). The map is piecewise smooth: these choices switch on
  sets of measure zero, where the gradient is one-sided.

The graph of every iteration is kept until the backward pass, so memory grows linearly with
``n_iter``. Through many iterations the unrolled map can be very sensitive to its inputs (the
firm threshold's middle branch expands by ``eps / (eps - 1)`` per iteration): the gradient is
then still the exact local derivative, but says little about the loss beyond a tiny
neighbourhood (``scripts/example_learn_denoise.py`` shows it for ``lam``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from ..errors import InputError
from ..structures.meshes import Meshes, check_meshes
from .params import RestorationParams, load_params
from .pipeline import _params_per_mesh, restore


def unrolled_denoise(meshes: Meshes, params: RestorationParams | str | Sequence = "denoise-gaussian",
                     n_iter: int = 10, lam=None) -> torch.Tensor:
    """(V, 3) vertices after ``n_iter`` ADMM iterations of feature-aware denoising, differentiable.

    Args:
        meshes: noisy batch (float64 advised); its packed vertices may require grad.
        params: preset name, :class:`RestorationParams` or one per mesh (as :func:`restore`);
            their ``max_iter``, ``tol`` and ``n_solver`` are replaced by ``n_iter``, 0 and
            ``"direct"``.
        n_iter: number of ADMM iterations (>= 1).
        lam: fidelity weight replacing ``params.lam``: a number or a (B,) tensor, one per mesh,
            in normalised units (may require grad).

    Returns:
        (V, 3) packed denoised vertices in the input's units, with the autograd graph to the
        input vertices and ``lam`` (module doc: which gradients are exact).
    """
    check_meshes(meshes, "unrolled_denoise")
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 1:
        raise InputError(f"n_iter must be an integer >= 1, got {n_iter!r}")
    plist = [p.replace(max_iter=n_iter, tol=0.0, n_solver="direct") for p in _params_per_mesh(params, len(meshes))]
    return restore(meshes, plist, lam=lam, differentiable=True).meshes.verts_packed()


class DenoiseLayer(torch.nn.Module):
    """:func:`unrolled_denoise` with a learnable fidelity weight ``lam = exp(log_lam)``, shared by
    every mesh (the log keeps it positive under gradient steps).

    Args:
        params: preset name or :class:`RestorationParams` (one for all meshes).
        n_iter: unrolled ADMM iterations.
        lam: initial ``lam`` (> 0; default ``params.lam``).

    Shape: ``forward(meshes)`` -> (V, 3) packed denoised vertices.
    """

    def __init__(self, params: RestorationParams | str = "denoise-gaussian", n_iter: int = 10,
                 lam: float | None = None):
        super().__init__()
        self.params, self.n_iter = load_params(params), n_iter
        start = self.params.lam if lam is None else float(lam)
        if not (start > 0 and math.isfinite(start)):
            raise InputError(f"DenoiseLayer needs an initial lam > 0, got {start}")
        self.log_lam = torch.nn.Parameter(torch.tensor(math.log(start), dtype=torch.float64))

    @property
    def lam(self) -> torch.Tensor:
        """() current fidelity weight."""
        return self.log_lam.exp()

    def forward(self, meshes: Meshes) -> torch.Tensor:
        return unrolled_denoise(meshes, self.params, self.n_iter, lam=self.lam)
