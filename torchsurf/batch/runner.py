"""``run_folder``: one task over a folder's items, batched, resumable and optionally distributed.

The report ``OUT_DIR/report.jsonl`` holds one JSON line per item, its latest state: ``status``
(``"ok"`` or ``"failed"``), the outputs, ``seconds`` (its load time plus its share of its group's
run time), ``batch_size``, ``rank``, ``threads`` (torch threads of the process that ran it), and
``metrics`` or ``error``. Items finished by an earlier run are skipped and keep their earlier
line; failed items are tried again.

A folder scales with processes, not threads (:mod:`torchsurf.threads`): ``workers > 1`` runs
the pending items (of each rank, under torchrun) in that many spawned processes, each at this
process's thread count, in chunks of items of similar file size, so items still share batched
calls and a chunk that finishes early frees its worker for the next.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..atomic import atomic_path
from ..errors import InputError, TorchsurfError
from .plan import Item, assign_ranks, check_folders, group_items, make_plan
from .tasks import TASKS, Task

if TYPE_CHECKING:
    from .distributed import World

REPORT = "report.jsonl"


@dataclass(frozen=True)
class FolderRun:
    """Outcome of :func:`run_folder`.

    Attributes:
        records: this run's report lines, one per item processed now, in item order (on
            rank 0 every rank's; on the other ranks their own).
        skipped: names of the items finished by an earlier run.
        report: path of ``report.jsonl``.
        rank: this process's rank (0 without torchrun).
        n_failed: items that failed in this run, over all ranks.
    """

    records: list[dict]
    skipped: list[str]
    report: Path
    rank: int
    n_failed: int

    @property
    def failed(self) -> list[str]:
        return [r["item"] for r in self.records if r["status"] != "ok"]

    @property
    def exit_code(self) -> int:
        """0 when no item failed (on any rank), else 1."""
        return 1 if self.n_failed else 0


def _describe(exc: Exception) -> str:
    return f"{type(exc).__name__}: {exc}"


def _record(item: Item, status: str, seconds: float, world: World, batch_size: int, **extra) -> dict:
    return {"item": item.name, "status": status, "outputs": [p.name for p in item.outputs],
            "seconds": seconds, "batch_size": batch_size, "rank": world.rank, "threads": world.threads, **extra}


def _run_group(task: Task, params, items: list[Item], loaded: list, load_s: list[float],
               world: World) -> list[dict]:
    """Run one group; if the call fails, run its items one at a time so only the bad one fails."""
    t0 = time.perf_counter()
    try:
        metrics = task.run(loaded, params, [it.outputs for it in items])
    except Exception as exc:  # noqa: BLE001 -- a bad item must not stop the folder
        if len(items) > 1:
            return [r for i in range(len(items))
                    for r in _run_group(task, params, items[i:i + 1], loaded[i:i + 1], load_s[i:i + 1], world)]
        return [_record(items[0], "failed", load_s[0] + time.perf_counter() - t0, world, 1, error=_describe(exc))]
    share = (time.perf_counter() - t0) / len(items)
    return [_record(it, "ok", s + share, world, len(items), metrics=m) for it, s, m in zip(items, load_s, metrics)]


def _run_share(task: Task, params, items: list[Item], world: World, options: dict, max_batch: int,
               progress: bool) -> list[dict]:
    from tqdm.auto import tqdm

    records, ok, loaded, load_s = [], [], [], []
    bar = tqdm(total=len(items), desc=f"{task.name}" + (f" [rank {world.rank}]" if world.distributed else ""),
               disable=not progress, position=world.rank, leave=True)
    for item in items:
        t0 = time.perf_counter()
        try:
            loaded.append(task.load(item.path, options))
            ok.append(item)
            load_s.append(time.perf_counter() - t0)
        except Exception as exc:  # noqa: BLE001
            records.append(_record(item, "failed", time.perf_counter() - t0, world, 1, error=_describe(exc)))
            bar.update(1)
    for group in group_items([task.size(x) for x in loaded], max_batch, task.batchable, [task.key(x) for x in loaded]):
        records += _run_group(task, params, [ok[i] for i in group], [loaded[i] for i in group],
                              [load_s[i] for i in group], world)
        bar.update(len(group))
    bar.close()
    return records


def _chunks(items: list[Item], workers: int, max_batch: int) -> list[list[Item]]:
    """``items`` by file size, cut into runs of at most ``max_batch`` and at most an even share
    of the workers."""
    order = sorted(items, key=lambda it: (it.path.stat().st_size, it.name))
    size = max(1, min(max_batch, -(-len(order) // workers)))
    return [order[i:i + size] for i in range(0, len(order), size)]


def _run_chunk(task: str, params, items: list[Item], world: World, options: dict, max_batch: int) -> list[dict]:
    """One chunk in a worker process (the task goes by name: its functions do not pickle)."""
    import torch

    return _run_share(TASKS[task], params, items, replace(world, threads=torch.get_num_threads()), options,
                      max_batch, False)


def _run_workers(task: Task, params, items: list[Item], world: World, options: dict, max_batch: int,
                 progress: bool, workers: int) -> list[dict]:
    """:func:`_run_share` over ``items`` in ``workers`` spawned processes at ``world.threads`` threads."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm.auto import tqdm

    from ..threads import set_threads

    records = []
    bar = tqdm(total=len(items), desc=f"{task.name} [{workers} workers]", disable=not progress, leave=True)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=set_threads,
                             initargs=(world.threads,)) as pool:
        jobs = {pool.submit(_run_chunk, task.name, params, chunk, world, options, max_batch): len(chunk)
                for chunk in _chunks(items, workers, max_batch)}
        for job in as_completed(jobs):
            records += job.result()
            bar.update(jobs[job])
    bar.close()
    return sorted(records, key=lambda r: r["item"])


def _read_report(path: Path) -> dict[str, dict]:
    """Earlier report lines by item (unreadable lines are dropped: their items simply rerun)."""
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            out[rec["item"]] = rec
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _write_report(path: Path, records: dict[str, dict]) -> None:
    with atomic_path(path, overwrite=True) as tmp:
        tmp.write_text("".join(json.dumps(records[k]) + "\n" for k in sorted(records)))


def _plan(task: Task, in_dir, out_dir, world_size: int):
    """Rank 0's plan and the ranks' shares of its pending items (by file size), or the error
    message it met (broadcast either way, so no rank hangs)."""
    try:
        plan = make_plan(task, in_dir, out_dir)
        plan.out_dir.mkdir(parents=True, exist_ok=True)
        return plan, assign_ranks([it.path.stat().st_size for it in plan.pending], world_size), None
    except (TorchsurfError, OSError) as exc:
        return None, None, str(exc)


def run_folder(task: str, in_dir, out_dir, config=None, assignments=(), max_batch: int = 16,
               device: str = "cpu", mask_dir=None, progress: bool = True, workers: int = 1) -> FolderRun:
    """Run ``task`` over every item of ``in_dir`` not yet finished in ``out_dir``.

    Under ``torchrun`` (``WORLD_SIZE > 1``) the pending items are split across the ranks by
    file size (largest first, to the least loaded rank), each item is processed by exactly one
    rank, and rank 0 merges the records into the report.

    Args:
        task: a name of :data:`~torchsurf.batch.tasks.TASKS`.
        config, assignments: the single command's ``--config`` (``None``: its preset) and
            ``--set key=value`` options.
        max_batch: at most this many items per call (items of similar size share a call).
        device: ``"cpu"`` or ``"cuda"`` (under torchrun: the GPU of each rank's ``LOCAL_RANK``).
        mask_dir: folder of masks named like the inputs (osmosis tasks).
        workers: processes that run this rank's items (1: this process), each at this
            process's torch thread count.

    Raises:
        InputError: unknown task, bad parameters, a missing or empty input folder, a missing
            option the task requires.
    """
    if task not in TASKS:
        raise InputError(f"unknown batch task {task!r}; choose from {sorted(TASKS)}")
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    spec = TASKS[task]
    if spec.needs_mask_dir and mask_dir is None:
        raise InputError(f"batch task {task!r} needs a mask folder (--mask-dir)")
    if mask_dir is not None and not Path(mask_dir).is_dir():
        raise InputError(f"mask folder {mask_dir} does not exist or is not a folder")
    check_folders(in_dir, out_dir)  # before the method code loads; rank 0's plan checks again
    params = spec.load_params(config, list(assignments))
    from .distributed import broadcast, gather, join_world, leave_world

    world = join_world(device)
    try:
        plan, shares, error = broadcast(_plan(spec, in_dir, out_dir, world.size) if world.rank == 0 else None, world)
        if error:
            raise InputError(error)
        mine = [plan.pending[i] for i in shares[world.rank]]
        options = {"device": world.device, "mask_dir": mask_dir}
        if workers > 1 and len(mine) > 1:
            records = _run_workers(spec, params, mine, world, options, max_batch, progress, workers)
        else:
            records = _run_share(spec, params, mine, world, options, max_batch, progress)
        every = gather(records, world)
        report = plan.out_dir / REPORT
        if world.rank == 0:
            records = sorted((r for rs in every for r in rs), key=lambda r: r["item"])
            merged = _read_report(report)
            merged.update({r["item"]: r for r in records})
            present = {it.name for it in plan.finished + plan.pending}  # lines of removed inputs are dropped
            merged = {k: v for k, v in merged.items() if k in present}
            _write_report(report, merged)
        n_failed = broadcast(sum(r["status"] != "ok" for r in records) if world.rank == 0 else None, world)
        return FolderRun(records, [it.name for it in plan.finished], report, world.rank, n_failed)
    finally:
        leave_world(world)
