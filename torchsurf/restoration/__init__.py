"""Variational mesh restoration (thesis ch. 2): feature-aware denoising, hole filling and
context-aware completion by ADMM on the energy (2.4), with the noise model and its estimate, the
guidance mask, the metrics, two classic baselines, and the denoiser as a differentiable layer
(:mod:`.unrolled`)."""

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
           "estimate_noise_level",
           "feature_gate",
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
    ".guidance": ("feature_gate",),
    ".noise": ("add_noise", "estimate_noise_level"),
    ".params": ("PRESETS", "RestorationParams", "load_params"),
    ".pipeline": ("RestorationResult", "denoise", "restore"),
    ".tasks": ("Completed", "FilledHoles", "complete", "fill_holes"),
    ".unrolled": ("DenoiseLayer", "unrolled_denoise"),
})
