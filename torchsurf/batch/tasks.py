"""Tasks that ``torchsurf batch`` runs: each wraps the function behind a single-item command.

A :class:`Task` says which files of the input folder are items, what each item's outputs are,
how to load and validate one item (so a bad file fails alone, before any batch is formed), how
big it is (to group items of similar size), which items may share a call, and how to run a
group of loaded items, writing their outputs atomically and returning one metrics dict per item.

Batch options (``options``) reach every task's ``load``: ``device`` always, ``mask_dir`` (a
folder of masks named like the inputs) where the task needs it.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import parse_assignment

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class Task:
    """One batch task.

    Attributes:
        name: the task's name on the command line (that of its single-item command).
        suffixes: input files of these suffixes (lower case) are the items.
        outputs: ``(input path, output folder) -> output paths``; an item whose outputs all
            exist is finished and skipped.
        load_params: ``(config or None, ["key=value", ...]) -> params``: the single command's
            ``--config`` (``None``: its default preset) and ``--set`` options.
        load: ``(path, options) -> item``, validating it (raises a torchsurf error).
        size: ``item -> int``, the cost measure used to group items of similar size.
        run: ``(items, params, outputs) -> [metrics]``: runs a group, writes every item's
            outputs atomically, returns one JSON-ready dict per item.
        batchable: whether several items may share one call (else each group has one item).
        key: ``item -> hashable``: only items with equal keys share a call (e.g. image shapes).
        needs_mask_dir: the task cannot run without ``mask_dir``.
    """

    name: str
    suffixes: tuple[str, ...]
    outputs: Callable[[Path, Path], list[Path]]
    load_params: Callable[[Any, Sequence[str]], Any]
    load: Callable[[Path, dict], Any]
    size: Callable[[Any], int]
    run: Callable[[Sequence, Any, Sequence[Sequence[Path]]], list[dict]]
    batchable: bool = True
    key: Callable[[Any], Hashable] = lambda item: None
    needs_mask_dir: bool = False


def _same_name(path: Path, out_dir: Path) -> list[Path]:
    return [out_dir / path.name]


def _restoration_params(preset: str):
    def load(config, assignments: Sequence[str]):
        from ..restoration.params import load_params

        return load_params(preset if config is None else config, dict(map(parse_assignment, assignments)))

    return load


def _load_mesh(path: Path, options: dict):
    from ..structures.meshes import Meshes

    return Meshes.load(path, device=options["device"])


def _n_verts(mesh) -> int:
    return int(mesh.verts_packed().shape[0])


def _join(meshes):
    """One batch of already validated single meshes."""
    from ..structures.meshes import Meshes

    if len(meshes) == 1:
        return meshes[0]
    return Meshes([m.verts_packed() for m in meshes], [m.faces_packed() for m in meshes], validate=False)


def _admm_metrics(report: dict) -> list[dict]:
    return [{"iterations": m["iterations"], "converged": m["converged"], "noise_level": m["noise_level"],
             "kept_input": m["safeguard"]["kept_input"], "energy_initial": m["energy_initial"],
             "energy_final": m["energy"][-1] if m["energy"] else m["energy_initial"],
             "sharp_edges": m["sharp_edges"], "stop_reason": report["stop_reason"], "params": m["params"]}
            for m in report["meshes"]]


def _denoise(items, params, outputs) -> list[dict]:
    from ..restoration.pipeline import denoise

    result = denoise(_join(items), params)
    result.meshes.save([o[0] for o in outputs])
    return _admm_metrics(result.report())


def _fill_holes(items, params, outputs) -> list[dict]:
    from ..restoration.tasks import fill_holes

    (mesh,), ((out,),) = items, outputs
    filled = fill_holes(mesh, params)
    filled.result.meshes.save(out)
    metrics = _admm_metrics(filled.result.report())[0]
    return [{**metrics, "filled_loops": len(filled.filling.loops),
             "patch_vertices": int(filled.filling.patch_vertices.sum())}]


def _segment_params(config, assignments: Sequence[str]):
    from ..spectral.params import load_params

    return load_params(config or "segment", dict(map(parse_assignment, assignments)))


def _segment_outputs(path: Path, out_dir: Path) -> list[Path]:
    return [out_dir / f"{path.stem}.npy", out_dir / f"{path.stem}.ply"]


def _segment(items, params, outputs) -> list[dict]:
    import numpy as np

    from ..spectral.commands import write_segmentation
    from ..spectral.segmentation import segment

    batch = _join(items)
    result = segment(batch, params)
    labels = result.labels.cpu().numpy()
    ptr = batch.vertex_ptr.tolist()
    eig = result.eigen.report()
    for b, (mesh, (npy, ply)) in enumerate(zip(items, outputs)):
        write_segmentation(mesh.verts_packed().cpu().numpy(), mesh.faces_packed().cpu().numpy(),
                           labels[ptr[b]:ptr[b + 1]], npy, ply)
    keys = ("lambda_rp", "lambda_ols", "rmsr", "porth", "iterations")
    return [{"segment_sizes": np.bincount(labels[ptr[b]:ptr[b + 1]], minlength=params.k).tolist(),
             **{k: eig[b][k] for k in keys}} for b in range(len(items))]


def _osmosis_params(action: str):
    def load(config, assignments: Sequence[str]):
        from ..osmosis.commands import resolve_params

        return resolve_params(action, config, dict(map(parse_assignment, assignments)))[0]

    return load


def _load_image(mask: str):
    """Loader of an image and its mask ``mask_dir/<name>`` (black = band or edges, as in the
    authors' data): ``"required"``, ``"optional"`` (compact data: Canny edges without one)."""
    def load(path: Path, options: dict):
        from ..errors import InputError
        from ..osmosis.images import read_image, read_mask

        image = read_image(path).to(options["device"])
        folder = options.get("mask_dir")
        if folder is None and mask == "optional":
            return image, None
        mask_path = Path(folder) / path.name
        if not mask_path.is_file():
            raise InputError(f"{path.name}: no mask {mask_path}")
        band = ~read_mask(mask_path).to(options["device"])
        if band.shape[-2:] != image.shape[-2:]:
            raise InputError(f"{mask_path}: mask is {tuple(band.shape[-2:])} pixels but {path} is "
                             f"{tuple(image.shape[-2:])}")
        return image, band

    return load


def _pixels(item) -> int:
    return item[0].shape[-2] * item[0].shape[-1]


def _image_key(item) -> Hashable:
    return tuple(item[0].shape[1:]), item[1] is None


def _osmosis(action: str):
    def run(items, params, outputs) -> list[dict]:
        import torch

        from ..atomic import atomic_path
        from ..osmosis.compact import compact_representation
        from ..osmosis.images import quantize, write_image
        from ..osmosis.shadow import remove_shadow

        f = torch.cat([x for x, _ in items])
        masks = None if items[0][1] is None else torch.cat([m for _, m in items])
        if action == "compact":
            result = compact_representation(f, masks, params, progress=False)
        else:
            result = remove_shadow(f, masks, params, progress=False)
        out = quantize(result.image)
        for b, (path,) in enumerate(outputs):
            with atomic_path(path) as tmp:
                write_image(tmp, out[b:b + 1])
        rep = result.report()
        return [{"steps": rep["steps"][b], "converged": rep["converged"][b], "stop_reason": rep["stop_reason"]}
                for b in range(len(items))]

    return run


def _image_task(action: str, mask: str) -> Task:
    return Task(f"osmosis-{action}", IMAGE_SUFFIXES, _same_name, _osmosis_params(action), _load_image(mask),
                _pixels, _osmosis(action), key=_image_key, needs_mask_dir=mask == "required")


TASKS: dict[str, Task] = {
    "denoise": Task("denoise", MESH_SUFFIXES, _same_name, _restoration_params("denoise-gaussian"), _load_mesh, _n_verts, _denoise),
    "fill-holes": Task("fill-holes", MESH_SUFFIXES, _same_name, _restoration_params("fill-holes"), _load_mesh, _n_verts,
                       _fill_holes, batchable=False),
    "segment": Task("segment", MESH_SUFFIXES, _segment_outputs, _segment_params, _load_mesh, _n_verts, _segment),
    "osmosis-remove-shadow": _image_task("remove-shadow", "required"),
    "osmosis-remove-spotlight": _image_task("remove-spotlight", "required"),
    "osmosis-compact": _image_task("compact", "optional"),
}
"""The registered tasks by name."""
