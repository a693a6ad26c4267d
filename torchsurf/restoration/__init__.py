"""Variational mesh restoration (thesis ch. 2): feature-aware denoising, hole filling and
context-aware completion by ADMM on the energy (2.4), with the noise model, the metrics, two classic
baselines, and the denoiser as a differentiable layer (:mod:`.unrolled`)."""

from ..lazy import lazy_package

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

lazy_package(__name__, {
    ".baselines": ("bilateral_normal_filtering", "taubin_smoothing"),
    ".metrics": ("hausdorff", "mean_normal_angle", "msae", "vertex_error"),
    ".noise": ("add_noise",),
    ".params": ("PRESETS", "RestorationParams", "load_params"),
    ".pipeline": ("RestorationResult", "denoise", "restore"),
    ".tasks": ("Completed", "FilledHoles", "complete", "fill_holes"),
    ".unrolled": ("DenoiseLayer", "unrolled_denoise"),
})
