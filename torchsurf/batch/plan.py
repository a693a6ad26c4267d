"""What a folder run will do: its items, which are finished, and the groups they run in.

Items are the input folder's files with the task's suffixes, in name order. An item is
finished when all its outputs exist (outputs are written atomically, so an existing output is
a complete one). Pending items are loaded one by one (a bad file fails there, alone), then
grouped by size so that one call never pads a small mesh against a large one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from .tasks import Task

#: Items of one group differ in size by at most this factor.
SIZE_RATIO = 2.0


@dataclass(frozen=True)
class Item:
    """One input file: its name (relative to the input folder), path and output paths."""

    name: str
    path: Path
    outputs: tuple[Path, ...]

    @property
    def finished(self) -> bool:
        return all(p.exists() for p in self.outputs)


@dataclass
class Plan:
    """The items of a run: ``finished`` ones are skipped, ``pending`` ones run."""

    task: str
    in_dir: Path
    out_dir: Path
    finished: list[Item] = field(default_factory=list)
    pending: list[Item] = field(default_factory=list)


def check_folders(in_dir: str | Path, out_dir: str | Path) -> tuple[Path, Path]:
    """The resolved input and output folders.

    Raises:
        InputError: ``in_dir`` is not a folder, ``out_dir`` is it or is a file.
    """
    src, dst = Path(in_dir).expanduser().resolve(), Path(out_dir).expanduser().resolve()
    if not src.is_dir():
        raise InputError(f"input folder {src} does not exist or is not a folder")
    if src == dst:
        raise InputError(f"the output folder must differ from the input folder {src}")
    if dst.exists() and not dst.is_dir():
        raise InputError(f"output path {dst} exists and is not a folder")
    return src, dst


def make_plan(task: Task, in_dir: str | Path, out_dir: str | Path) -> Plan:
    """List ``in_dir``'s items for ``task`` and split them into finished and pending.

    Raises:
        InputError: see :func:`check_folders`; ``in_dir`` holds no item.
    """
    src, dst = check_folders(in_dir, out_dir)
    files = sorted(p for p in src.iterdir() if p.is_file() and p.suffix.lower() in task.suffixes)
    if not files:
        raise InputError(f"{src} holds no {'/'.join(task.suffixes)} file for task {task.name!r}")
    plan = Plan(task.name, src, dst)
    for p in files:
        item = Item(p.name, p, tuple(task.outputs(p, dst)))
        (plan.finished if item.finished else plan.pending).append(item)
    return plan


def group_items(sizes: list[int], max_batch: int, batchable: bool = True, keys: list | None = None
                ) -> list[list[int]]:
    """Groups of positions into ``sizes``: in increasing size, each group at most ``max_batch``
    items of one key (``keys``, default all equal) whose sizes differ by at most
    :data:`SIZE_RATIO` (one item per group if not ``batchable``).

    Returns:
        list of groups, each a list of positions (every position exactly once).
    """
    if max_batch < 1:
        raise InputError(f"max_batch must be >= 1, got {max_batch}")
    keys = [None] * len(sizes) if keys is None else keys
    open_groups: dict = {}  # key -> the group being filled
    groups: list[list[int]] = []
    for i in sorted(range(len(sizes)), key=lambda i: (sizes[i], i)):
        g = open_groups.get(keys[i])
        if batchable and g is not None and len(g) < max_batch and sizes[i] <= SIZE_RATIO * max(sizes[g[0]], 1):
            g.append(i)
        else:
            open_groups[keys[i]] = [i]
            groups.append(open_groups[keys[i]])
    return groups


def assign_ranks(costs: list[int], world_size: int) -> list[list[int]]:
    """Deal work units (by cost, largest first) to the least loaded of ``world_size`` ranks.

    Returns:
        per rank, the positions of its units in increasing order (deterministic).
    """
    load = [0] * world_size
    ranks: list[list[int]] = [[] for _ in range(world_size)]
    for i in sorted(range(len(costs)), key=lambda i: (-costs[i], i)):
        r = min(range(world_size), key=lambda r: (load[r], r))
        ranks[r].append(i)
        load[r] += costs[i]
    return [sorted(r) for r in ranks]
