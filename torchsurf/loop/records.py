"""Records of a run: :class:`History`, :class:`StepInfo`, :class:`RunResult`, :class:`Checkpoint`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Literal, Mapping, Optional, Tuple

import torch
from torch import Tensor

from .scheme import Scheme, State

StopReason = Literal["converged", "max_iter", "time_budget", "stopped by callback"]
CONVERGED: StopReason = "converged"
MAX_ITER: StopReason = "max_iter"
TIME_BUDGET: StopReason = "time_budget"
STOPPED: StopReason = "stopped by callback"


class History:
    """Per-iteration record of a run, on the CPU in float64.

    Row ``k - 1`` holds iteration ``k``. An entry is NaN for an item that was not stepped at that
    iteration (it had converged), so per-item curves end where the item froze.

    Attributes (tensors, built on access):
        residuals: ``(iters, n_items)`` float64.
        energies: ``(iters, n_items)`` float64, or ``None`` when the scheme has no energies.
        initial_energies: ``(n_items,)`` float64 energies of the initial state, or ``None``.
        active: ``(iters, n_items)`` bool, items stepped at each iteration.
        times: ``(iters,)`` float64, seconds from the start of the (first, if resumed) run to
            the end of each iteration.
    """

    def __init__(self, n_items: int, initial_energies: Optional[Tensor] = None):
        self.n_items = int(n_items)
        self.initial_energies = initial_energies
        self._res: List[Tensor] = []
        self._en: List[Tensor] = []
        self._act: List[Tensor] = []
        self._times: List[float] = []
        self._cache: Dict[str, Tensor] = {}

    def __len__(self) -> int:
        return len(self._res)

    def __repr__(self) -> str:
        return (f"History(iters={len(self)}, n_items={self.n_items}, "
                f"energies={'yes' if self.has_energies else 'no'})")

    @property
    def has_energies(self) -> bool:
        return self.initial_energies is not None

    def append(self, residuals: Tensor, energies: Optional[Tensor], active: Tensor, t: float) -> None:
        """Record one iteration (``(n_items,)`` CPU tensors; NaN already set for inactive items)."""
        self._res.append(residuals)
        if energies is not None:
            self._en.append(energies)
        self._act.append(active.clone())
        self._times.append(float(t))
        self._cache.clear()

    def _stacked(self, name: str, rows: List[Tensor], dtype: torch.dtype) -> Tensor:
        if name not in self._cache:
            self._cache[name] = (torch.stack(rows) if rows
                                 else torch.zeros(0, self.n_items, dtype=dtype))
        return self._cache[name]

    @property
    def residuals(self) -> Tensor:
        return self._stacked("res", self._res, torch.float64)

    @property
    def energies(self) -> Optional[Tensor]:
        return self._stacked("en", self._en, torch.float64) if self.has_energies else None

    @property
    def active(self) -> Tensor:
        return self._stacked("act", self._act, torch.bool)

    @property
    def times(self) -> Tensor:
        return torch.tensor(self._times, dtype=torch.float64)

    def state_dict(self) -> dict:
        """Plain dict of CPU tensors (for ``torch.save`` with ``weights_only`` loading)."""
        return {"n_items": self.n_items, "residuals": self.residuals.clone(),
                "energies": None if self.energies is None else self.energies.clone(),
                "initial_energies": self.initial_energies, "active": self.active.clone(),
                "times": self.times}

    @classmethod
    def from_state_dict(cls, d: Mapping) -> "History":
        h = cls(int(d["n_items"]), d["initial_energies"])
        res, act, times = d["residuals"], d["active"], d["times"]
        en = d["energies"]
        for k in range(res.shape[0]):
            h.append(res[k], None if en is None else en[k], act[k], float(times[k]))
        return h


@dataclass
class StepInfo:
    """What callbacks see. Per-item tensors are ``(n_items,)`` on the CPU.

    Attributes:
        iteration: iteration just finished (``on_step``) or the starting one (``on_start``:
            0, or the checkpoint's iteration when resuming).
        residuals: this iteration's residuals (NaN for items not stepped); ``None`` in on_start.
        energies: this iteration's energies (NaN for items not stepped) or ``None``.
        active: items still iterating after this iteration.
        converged: items that have converged.
        iterations: steps taken by each item.
        history: the run's :class:`History` so far.
        elapsed: seconds since this call of :func:`run` started.
        scheme: the scheme being run.
        inputs: input files of the run (the checkpoint resumed from); never overwrite them.
        max_iter, tol: the run's settings.
    """

    iteration: int
    residuals: Optional[Tensor]
    energies: Optional[Tensor]
    active: Tensor
    converged: Tensor
    iterations: Tensor
    history: History
    elapsed: float
    scheme: Scheme
    inputs: Tuple[Path, ...] = ()
    max_iter: int = 0
    tol: float = 0.0


@dataclass
class RunResult:
    """Outcome of :func:`run`.

    Attributes:
        state: final state (dict of tensors, on the scheme's devices).
        history: per-iteration :class:`History`.
        converged: ``(n_items,)`` bool (CPU), items whose residual fell below ``tol``.
        iterations: ``(n_items,)`` long (CPU), steps taken by each item.
        stop_reason: ``"converged" | "max_iter" | "time_budget" | "stopped by callback"``.
        elapsed: seconds spent in this call (a resumed run counts only its own time).
        iteration: last iteration number (counted across resumes).
    """

    state: State
    history: History
    converged: Tensor
    iterations: Tensor
    stop_reason: StopReason
    elapsed: float
    iteration: int

    @property
    def n_items(self) -> int:
        return int(self.converged.shape[0])


@dataclass
class Checkpoint:
    """A loaded checkpoint (see :func:`load_checkpoint`); pass it as ``run(resume_from=...)``."""

    iteration: int
    state: State
    history: History
    converged: Tensor
    iterations: Tensor
    scheme: str
    path: Optional[Path] = None
