"""torch.distributed for folder runs: one process per rank under ``torchrun``.

``torchrun --nproc_per_node=N -m torchsurf batch ...`` starts N processes with ``RANK``,
``WORLD_SIZE`` and a rendezvous in their environment. Rank 0 lists the folder and broadcasts
the plan, so every rank sees the same items even while outputs appear; each rank runs its
share; rank 0 gathers the records and writes the report. On several machines the same command
runs on each node with ``--nnodes``, ``--node_rank`` and ``--rdzv_endpoint`` (or
``--master_addr``/``--master_port``); the input and output folders must then be the same paths on
a shared file system, since rank 0's listing is what every rank reads and writes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class World:
    """This process's place: ``rank`` of ``size``; ``device`` for its tensors; ``threads``: its
    torch thread count."""

    rank: int
    size: int
    device: str
    threads: int = 1

    @property
    def distributed(self) -> bool:
        return self.size > 1


def launched() -> bool:
    """Whether this process was started by ``torchrun`` with more than one rank."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def join_world(device: str = "cpu") -> World:
    """Join the process group when launched by ``torchrun`` (gloo on CPU, nccl on CUDA).

    ``device="cuda"`` gives each rank the GPU of its ``LOCAL_RANK``.
    """
    if not launched():
        return World(0, 1, device, torch.get_num_threads())
    if device.startswith("cuda"):
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        device = f"cuda:{local}"
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return World(dist.get_rank(), dist.get_world_size(), device, torch.get_num_threads())


def broadcast(obj, world: World):
    """Rank 0's ``obj`` on every rank (picklable objects)."""
    if not world.distributed:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def gather(obj, world: World) -> list | None:
    """On rank 0, the list of every rank's ``obj`` (in rank order); ``None`` elsewhere."""
    if not world.distributed:
        return [obj]
    out = [None] * world.size if world.rank == 0 else None
    dist.gather_object(obj, out, dst=0)
    return out


def leave_world(world: World) -> None:
    if world.distributed and dist.is_initialized():
        dist.destroy_process_group()
