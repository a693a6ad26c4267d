"""Variational mesh restoration (thesis ch. 2): feature-aware denoising, hole filling and
context-aware completion by ADMM on the energy (2.4), with the noise model, the metrics, two classic
baselines, and the denoiser as a differentiable layer (:mod:`.unrolled`)."""

from .baselines import bilateral_normal_filtering, taubin_smoothing
from .metrics import hausdorff, mean_normal_angle, msae, vertex_error
from .noise import add_noise
from .params import PRESETS, RestorationParams, load_params
from .pipeline import RestorationResult, denoise, restore
from .tasks import Completed, FilledHoles, complete, fill_holes
from .unrolled import DenoiseLayer, unrolled_denoise

__all__ = [
           "PRESETS",
           "Completed",
           "DenoiseLayer",
           "FilledHoles",
           "RestorationParams",
           "RestorationResult",
           "add_noise",
           "bilateral_normal_filtering",
           "complete",
           "denoise",
           "fill_holes",
           "hausdorff",
           "load_params",
           "mean_normal_angle",
           "msae",
           "restore",
           "taubin_smoothing",
           "unrolled_denoise",
           "vertex_error",
]
