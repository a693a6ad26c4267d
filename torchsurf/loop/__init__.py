"""Batched iterative loop of torchsurf: every iterative scheme runs through :func:`run`.

A method subclasses :class:`Scheme` (``init``, ``step``, optional ``item_index``,
``residuals``, ``energies``); :func:`run` / :class:`Runner` iterate it with per-item
convergence, freezing, a non-finite guard, a time budget, callbacks and checkpoints, and return
a :class:`RunResult` with a :class:`History`.
"""

from .callbacks import Callback, CheckpointCallback, LogCallback
from .checkpoint import load_checkpoint, save_checkpoint
from .records import CONVERGED, MAX_ITER, STOPPED, TIME_BUDGET, Checkpoint, History, RunResult, StepInfo, StopReason
from .runner import Runner, run
from .scheme import ItemIndex, Scheme, State, item_median, item_norm, item_sum, relative_change

__all__ = [
    "Scheme", "State", "ItemIndex", "item_sum", "item_norm", "item_median", "relative_change",
    "run", "Runner", "RunResult", "History", "StepInfo", "StopReason",
    "CONVERGED", "MAX_ITER", "TIME_BUDGET", "STOPPED",
    "Checkpoint", "load_checkpoint", "save_checkpoint",
    "Callback", "LogCallback", "CheckpointCallback",
]
