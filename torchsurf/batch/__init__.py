"""Dataset-scale runs: one task over every item of a folder, batched, resumable, on one process
or split across the ranks of ``torchrun`` (torch.distributed).

- :mod:`.tasks`: the task registry (each entry wraps the single-item command's code path);
- :mod:`.plan`: finding items, skipping finished ones, grouping items of similar size;
- :mod:`.distributed`: the process group, the plan's broadcast and the reports' gather;
- :mod:`.runner`: :func:`run_folder`, which ties them together and writes ``report.jsonl``.
"""

from ..lazy import lazy_package

__all__ = ["TASKS", "FolderRun", "Item", "Plan", "Task", "group_items", "make_plan", "run_folder"]

lazy_package(__name__, {
    ".plan": ("Item", "Plan", "group_items", "make_plan"),
    ".runner": ("FolderRun", "run_folder"),
    ".tasks": ("TASKS", "Task"),
})
