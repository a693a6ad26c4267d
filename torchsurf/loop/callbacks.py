"""Callbacks of :func:`torchsurf.loop.run`: a base class, logging and checkpointing.

Hooks, called in the order the callbacks were given:

* ``on_start(scheme, state, info)`` once, before the first step (``info.iteration`` is the
  starting iteration: 0, or the checkpoint's when resuming);
* ``on_step(iteration, state, info)`` after every iteration, once the state is merged and the
  convergence masks updated. **Return ``True`` to stop the run** (stop reason
  ``"stopped by callback"``); ``None``/``False`` continue. Every callback still sees the step;
* ``on_end(result)`` once, with the :class:`~torchsurf.loop.RunResult`, when the run ends
  normally (not when it raises).

``info`` is a :class:`~torchsurf.loop.StepInfo`. Callbacks must not modify ``state`` in place.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import torch

from ..errors import InputError
from .checkpoint import _scheme_name, save_checkpoint
from .records import RunResult, StepInfo
from .scheme import Scheme, State


class Callback:
    """Base class: override the hooks you need (all default to doing nothing)."""

    def on_start(self, scheme: Scheme, state: State, info: StepInfo) -> None:
        """Before the first step."""

    def on_step(self, iteration: int, state: State, info: StepInfo) -> Optional[bool]:
        """After iteration ``iteration``; return ``True`` to stop the run."""
        return None

    def on_end(self, result: RunResult) -> None:
        """After the last step."""


def _fmt(values: torch.Tensor) -> str:
    return "[" + ", ".join("-" if v != v else f"{v:.3e}" for v in values.tolist()) + "]"


class LogCallback(Callback):
    """Log residuals and energies every ``every`` iterations through :mod:`logging`.

    Args:
        every: log at iterations that are multiples of ``every`` (and at start and end).
        logger: a :class:`logging.Logger` or a logger name; default ``"torchsurf.loop"``.
        level: logging level of the messages.
        max_items: list per-item values when ``n_items <= max_items``; otherwise min/max only.
    """

    def __init__(self, every: int = 10, logger: Union[None, str, logging.Logger] = None,
                 level: int = logging.INFO, max_items: int = 8):
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise InputError(f"LogCallback: every must be an int >= 1, got {every!r}")
        self.every, self.level, self.max_items = every, level, max_items
        self.logger = (logger if isinstance(logger, logging.Logger)
                       else logging.getLogger(logger or "torchsurf.loop"))

    def _summary(self, label: str, values: Optional[torch.Tensor]) -> str:
        if values is None:
            return ""
        if values.numel() <= self.max_items:
            return f", {label} {_fmt(values)}"
        finite = values[values == values]
        if finite.numel() == 0:
            return ""
        return f", {label} min {float(finite.min()):.3e} max {float(finite.max()):.3e}"

    def on_start(self, scheme: Scheme, state: State, info: StepInfo) -> None:
        n = int(info.active.numel())
        self.logger.log(self.level, "%s: start at iteration %d, %d/%d items active (max_iter %d, tol %g)",
                        type(scheme).__name__, info.iteration, int(info.active.sum()), n, info.max_iter,
                        info.tol)

    def on_step(self, iteration: int, state: State, info: StepInfo) -> None:
        if iteration % self.every:
            return None
        n = int(info.active.numel())
        self.logger.log(self.level, "iteration %d: %d/%d items active%s%s", iteration,
                        int(info.active.sum()), n, self._summary("residuals", info.residuals),
                        self._summary("energies", info.energies))
        return None

    def on_end(self, result: RunResult) -> None:
        self.logger.log(self.level, "stopped at iteration %d (%s): %d/%d items converged in %.3f s",
                        result.iteration, result.stop_reason, int(result.converged.sum()), result.n_items,
                        result.elapsed)


class CheckpointCallback(Callback):
    """Save a resumable checkpoint every ``every`` iterations (atomic ``torch.save``).

    The file holds the state (on the CPU), the :class:`~torchsurf.loop.History`, the iteration
    and the per-item masks; continue with ``run(scheme, ..., resume_from=path)`` or
    ``resume_from=load_checkpoint(path)``.

    Args:
        path: output file; may contain ``{iteration}`` (``str.format`` field, e.g.
            ``"ckpt_{iteration:05d}.pt"``) to keep one file per checkpoint. A fixed path is
            replaced by each later checkpoint of the same run.
        every: save at iterations that are multiples of ``every``.
        overwrite: allow replacing files that existed before the run (otherwise InputError,
            raised in ``on_start`` for a fixed path).
        save_last: also save the final iteration when the run ends (if not just saved).
        inputs: further paths never to write over; the checkpoint a run resumes from is
            always protected.

    Attributes:
        written: paths written so far, in order.
    """

    def __init__(self, path: Union[str, os.PathLike], every: int = 10, overwrite: bool = False,
                 save_last: bool = False, inputs: Sequence[Union[str, os.PathLike]] = ()):
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise InputError(f"CheckpointCallback: every must be an int >= 1, got {every!r}")
        self.path = os.fspath(path)
        self.templated = "{" in self.path
        try:
            self.path.format(iteration=0)
        except (KeyError, IndexError, ValueError) as exc:
            raise InputError(f"CheckpointCallback: path {self.path!r} is not a valid template "
                             f"(only the field {{iteration}} is allowed): {exc}") from exc
        self.every, self.overwrite, self.save_last = every, overwrite, save_last
        self.inputs: Tuple[Path, ...] = tuple(Path(p).expanduser().resolve() for p in inputs)
        self.written: List[Path] = []
        self._run_inputs: Tuple[Path, ...] = ()
        self._scheme = ""
        self._last_saved = -1

    def target(self, iteration: int) -> Path:
        """Resolved output path for ``iteration``."""
        return Path(self.path.format(iteration=iteration)).expanduser().resolve()

    def on_start(self, scheme: Scheme, state: State, info: StepInfo) -> None:
        self._run_inputs = self.inputs + tuple(info.inputs)
        self._scheme = _scheme_name(scheme)
        self.written = []
        self._last_saved = -1
        if not self.templated:
            out = self.target(0)
            if out in self._run_inputs:
                raise InputError(f"CheckpointCallback: {out} is an input of this run (the checkpoint "
                                 "resumed from?); write checkpoints to another path")
            if out.exists() and not self.overwrite:
                raise InputError(f"CheckpointCallback: {out} exists; pass overwrite=True to replace it")

    def _save(self, iteration: int, state: State, info_or_result) -> None:
        out = self.target(iteration)
        own = out in self.written
        save_checkpoint(out, state, info_or_result.history, iteration, info_or_result.converged,
                        info_or_result.iterations, self._scheme, overwrite=self.overwrite or own,
                        inputs=self._run_inputs)
        if not own:
            self.written.append(out)
        self._last_saved = iteration

    def on_step(self, iteration: int, state: State, info: StepInfo) -> None:
        if iteration % self.every == 0:
            self._save(iteration, state, info)
        return None

    def on_end(self, result: RunResult) -> None:
        if self.save_last and self._last_saved != result.iteration:
            self._save(result.iteration, result.state, result)
