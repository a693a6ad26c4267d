"""The built-in default job (``torchsurf demo``): feature-aware denoising of a noisy CAD-like
box made in code, against the bilateral-normal and Taubin baselines, with a metrics JSON, a
before/after render and a convergence plot."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

from .atomic import check_output_path, write_json
from .config import read_yaml_mapping
from .errors import InputError
from .restoration.params import PRESETS, load_params

if TYPE_CHECKING:
    import torch

    from .structures import Meshes

#: The built-in default job; ``configs/demo.yaml`` holds the same values for editing.
DEFAULT_CONFIG = {
    "mesh": {"n": 12, "size": [2.0, 1.5, 1.0]},  # box with an n x n grid on every side
    "noise": {"gamma": 0.3, "direction": "normal", "seed": 0},  # sigma = gamma x mean edge length
    "denoise": {"preset": "denoise-gaussian", "overrides": {}},
}

OUTPUTS = ("noisy.obj", "denoised.obj", "before_after.png", "convergence.png", "metrics.json")


def load_config(path: str | Path | None) -> dict:
    """:data:`DEFAULT_CONFIG` updated from a YAML file; unknown or mistyped keys are errors."""
    config = {section: dict(values) for section, values in DEFAULT_CONFIG.items()}
    if path is None:
        return config
    p = Path(path)
    data = read_yaml_mapping(p, f"the config (sections {sorted(config)})")
    for section, values in data.items():
        if section not in config or not isinstance(values, dict):
            raise InputError(f"{p}: unknown section {section!r}; expected one of {sorted(config)}")
        for key, value in values.items():
            if key not in config[section]:
                raise InputError(f"{p}: unknown key {section}.{key}; expected one of {sorted(config[section])}")
            default = config[section][key]
            if type(value) is not type(default) and not (isinstance(default, float) and type(value) is int):
                raise InputError(f"{p}: {section}.{key} must be {type(default).__name__}, got {value!r}")
            config[section][key] = value
    if config["denoise"]["preset"] not in PRESETS:
        raise InputError(f"{p}: denoise.preset must be one of {sorted(PRESETS)}")
    load_params(config["denoise"]["preset"], config["denoise"]["overrides"])  # validates the overrides
    return config


def _scores(verts: torch.Tensor, clean: Meshes, seconds: float | None) -> dict:
    from .restoration.metrics import restoration_scores

    out = restoration_scores(clean.with_verts(verts), clean, samples=5000)[0]
    return out if seconds is None else {**out, "seconds": seconds}


def _timed(fn):
    t0 = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - t0


def run_demo(out: str | Path = "out", config: str | Path | None = None, overwrite: bool = False,
             quiet: bool = False) -> dict:
    """Run the demo; write the noisy and denoised meshes, ``before_after.png``,
    ``convergence.png`` and ``metrics.json`` to ``out``. Returns the metrics.

    Args:
        config: optional YAML file overriding :data:`DEFAULT_CONFIG` (see ``configs/demo.yaml``).
    """
    cfg = load_config(config)
    out = Path(out)
    for name in OUTPUTS:  # refuse before computing, not half-way through writing
        check_output_path(out / name, overwrite)
    import torch  # method code only now: a call that fails the checks above never loads it

    from .plot import plot_convergence, render_mean_curvature
    from .restoration import (
        add_noise,
        bilateral_normal_filtering,
        denoise,
        taubin_smoothing,
    )
    from .structures import Meshes, box

    v, f = box(cfg["mesh"]["n"], tuple(cfg["mesh"]["size"]))
    clean = Meshes(v, f)
    g = torch.Generator().manual_seed(cfg["noise"]["seed"])
    noisy = clean.with_verts(add_noise(clean, cfg["noise"]["gamma"], cfg["noise"]["direction"], generator=g))
    params = load_params(cfg["denoise"]["preset"], cfg["denoise"]["overrides"])
    result, seconds = _timed(lambda: denoise(noisy, params, progress=not quiet))
    bnf, t_bnf = _timed(lambda: bilateral_normal_filtering(noisy))
    taubin, t_taubin = _timed(lambda: taubin_smoothing(noisy))
    denoised = result.meshes.verts_packed()
    report = {
        "mesh": {"vertices": v.shape[0], "faces": f.shape[0], **cfg["mesh"]},
        "noise": cfg["noise"],
        "params": {"preset": cfg["denoise"]["preset"], **cfg["denoise"]["overrides"]},
        "threads": torch.get_num_threads(),
        "iterations": int(result.iterations[0]),
        "stop_reason": result.run.stop_reason,
        "noisy": _scores(noisy.verts_packed(), clean, None),
        "torchsurf_admm": _scores(denoised, clean, seconds),
        "bilateral_normal_filtering": _scores(bnf, clean, t_bnf),
        "taubin": _scores(taubin, clean, t_taubin),
    }

    out.mkdir(parents=True, exist_ok=True)
    render_mean_curvature([noisy, result.meshes], out / "before_after.png",
                          [f"noisy (gamma {cfg['noise']['gamma']})", "denoised"], overwrite=overwrite)
    plot_convergence(result.run, out / "convergence.png", energy_log=True, overwrite=overwrite,
                     title="ADMM restoration: energy (2.4) and relative change")
    noisy.save(out / "noisy.obj", overwrite=overwrite)
    result.meshes.save(out / "denoised.obj", overwrite=overwrite)
    write_json(out / "metrics.json", report, overwrite=overwrite)
    if not quiet:
        print(json.dumps(report, indent=2))
        print(f"outputs in {out.resolve()}")
    return report
