"""Variational mesh restoration (thesis ch. 2): feature-aware denoising, hole filling and
context-aware completion by ADMM on the energy (2.4), with the noise model, the metrics and two
classic baselines."""

from .baselines import bilateral_normal_filtering, taubin_smoothing
from .metrics import hausdorff, mean_normal_angle, msae, vertex_error
from .noise import add_noise
from .params import PRESETS, RestorationParams, load_params
from .pipeline import RestorationResult, denoise, restore
from .tasks import Completed, FilledHoles, complete, fill_holes

__all__ = [
           "PRESETS",
           "Completed",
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
           "vertex_error",
]
