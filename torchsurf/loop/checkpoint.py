"""Resumable snapshots of a run: atomic :func:`save_checkpoint` and validated :func:`load_checkpoint`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence, Union

import torch
from torch import Tensor

from ..atomic import atomic_path
from ..errors import InputError
from .records import Checkpoint, History
from .scheme import Scheme, State

CHECKPOINT_FORMAT = "torchsurf.loop.checkpoint"
CHECKPOINT_VERSION = 1

def save_checkpoint(path: Union[str, os.PathLike], state: State, history: History, iteration: int,
                    converged: Tensor, iterations: Tensor, scheme: Union[Scheme, str], *,
                    overwrite: bool = False, inputs: Sequence[Union[str, os.PathLike]] = ()) -> Path:
    """Atomically ``torch.save`` a resumable snapshot (state moved to the CPU). Returns the path.

    Refuses (``InputError``) to write over one of ``inputs``, or over an existing file unless
    ``overwrite``.
    """
    name = scheme if isinstance(scheme, str) else _scheme_name(scheme)
    payload = {
        "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "iteration": int(iteration),
        "scheme": name, "n_items": int(converged.shape[0]),
        "state": {k: v.detach().cpu() for k, v in state.items()},
        "history": history.state_dict(),
        "converged": converged.detach().cpu().clone(), "iterations": iterations.detach().cpu().clone(),
    }
    with atomic_path(path, overwrite=overwrite, inputs=inputs) as tmp:
        torch.save(payload, tmp)
    return Path(path).expanduser().resolve()


def load_checkpoint(path: Union[str, os.PathLike],
                    map_location: Union[str, torch.device] = "cpu") -> Checkpoint:
    """Read a checkpoint written by :class:`~torchsurf.loop.CheckpointCallback`.

    Raises:
        InputError: the file is missing, unreadable or not a torchsurf loop checkpoint.
    """
    p = Path(path).expanduser().resolve()
    if not p.is_file():
        raise InputError(f"checkpoint {p} does not exist")
    try:
        d = torch.load(p, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise InputError(f"checkpoint {p} cannot be read: {exc}") from exc
    if not isinstance(d, dict) or d.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{p} is not a torchsurf loop checkpoint")
    if d.get("version") != CHECKPOINT_VERSION:
        raise InputError(f"checkpoint {p} has version {d.get('version')}, expected {CHECKPOINT_VERSION}")
    return Checkpoint(iteration=int(d["iteration"]), state=dict(d["state"]),
                      history=History.from_state_dict(d["history"]), converged=d["converged"].cpu(),
                      iterations=d["iterations"].cpu(), scheme=str(d["scheme"]), path=p)


def _scheme_name(scheme: Scheme) -> str:
    t = type(scheme)
    return f"{t.__module__}.{t.__qualname__}"
