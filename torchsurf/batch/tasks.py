"""Tasks that ``torchsurf batch`` runs: each wraps the function behind a single-item command.

A :class:`Task` says which files of the input folder are items, what each item's outputs are,
how to load and validate one item (so a bad file fails alone, before any batch is formed), how
big it is (to group items of similar size) and how to run a group of loaded items, writing
their outputs atomically and returning one metrics dict per item.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off")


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
        load: ``(path, device) -> item``, validating it (raises a torchsurf error).
        size: ``item -> int``, the cost measure used to group items of similar size.
        run: ``(items, params, outputs) -> [metrics]``: runs a group, writes every item's
            outputs atomically, returns one JSON-ready dict per item.
        batchable: whether several items may share one call (else each group has one item).
    """

    name: str
    suffixes: tuple[str, ...]
    outputs: Callable[[Path, Path], list[Path]]
    load_params: Callable[[Any, Sequence[str]], Any]
    load: Callable[[Path, str], Any]
    size: Callable[[Any], int]
    run: Callable[[Sequence, Any, Sequence[Sequence[Path]]], list[dict]]
    batchable: bool = True


def _same_name(path: Path, out_dir: Path) -> list[Path]:
    return [out_dir / path.name]


def _restoration_params(preset: str):
    def load(config, assignments: Sequence[str]):
        from ..restoration.params import load_params, parse_assignment

        return load_params(preset if config is None else config, dict(map(parse_assignment, assignments)))

    return load


def _load_mesh(path: Path, device: str):
    from ..structures.meshes import Meshes

    return Meshes.load(path, device=device)


def _n_verts(mesh) -> int:
    return int(mesh.verts_packed().shape[0])


def _join(meshes):
    """One batch of already validated single meshes."""
    from ..structures.meshes import Meshes

    if len(meshes) == 1:
        return meshes[0]
    return Meshes([m.verts_packed() for m in meshes], [m.faces_packed() for m in meshes], validate=False)


def _admm_metrics(report: dict) -> list[dict]:
    return [{"iterations": m["iterations"], "converged": m["converged"], "energy_initial": m["energy_initial"],
             "energy_final": m["energy"][-1] if m["energy"] else m["energy_initial"],
             "sharp_edges": m["sharp_edges"], "stop_reason": report["stop_reason"]} for m in report["meshes"]]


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


TASKS: dict[str, Task] = {
    "denoise": Task("denoise", MESH_SUFFIXES, _same_name, _restoration_params("denoise-gaussian"), _load_mesh, _n_verts, _denoise),
    "fill-holes": Task("fill-holes", MESH_SUFFIXES, _same_name, _restoration_params("fill-holes"), _load_mesh, _n_verts,
                       _fill_holes, batchable=False),
}
"""The registered tasks by name."""
