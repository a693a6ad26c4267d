"""The iterative loop: :func:`run` (functional core) and :class:`Runner` (settings object).

Iteration ``k`` (1-based, counted across resumes) is::

    new      = scheme.step(state, active)             # active: (n_items,) bool
    check      new is finite on the rows of active items        -> NonFiniteError(k, ...)
    state_k  = rows of active items from new, others from state  (frozen items never change)
    r_k      = scheme.residuals(state_k, state)       # (n_items,)
    E_k      = scheme.energies(state_k)               # (n_items,) or None
    record   r_k, E_k of the items stepped (NaN for the others) in the History
    freeze     every active item with r_k < tol (converged)
    callbacks  on_step(k, state_k, info); a callback returning True stops the run

The run stops with reason, by priority: ``"converged"`` (no active item left), ``"stopped by
callback"``, ``"max_iter"`` (``k == max_iter``), ``"time_budget"`` (this call's elapsed time
>= ``time_budget``; checked after each step, a step is never interrupted).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Dict, Mapping, Optional, Sequence, Tuple, Union

import torch
from torch import Tensor
from tqdm.auto import tqdm

from ..errors import InputError, NonFiniteError, format_indices
from .checkpoint import _scheme_name, load_checkpoint
from .records import CONVERGED, MAX_ITER, STOPPED, TIME_BUDGET, Checkpoint, History, RunResult, StepInfo, StopReason
from .scheme import Scheme, State

if TYPE_CHECKING:  # pragma: no cover
    from .callbacks import Callback

logger = logging.getLogger("torchsurf.loop")


class _Layout:
    """Resolved item maps of a state: per-item keys, packed keys (with index) and global keys."""

    def __init__(self, scheme: Scheme, state: State, n_items: int):
        name = type(scheme).__name__
        _check_state(state, name, "init()")
        imap = scheme.item_index()
        if not isinstance(imap, Mapping):
            raise InputError(f"{name}.item_index() must return a dict, got {type(imap).__name__}")
        unknown = sorted(set(imap) - set(state))
        if unknown:
            raise InputError(f"{name}.item_index() names keys {unknown} that are not in the state "
                             f"(keys: {sorted(state)})")
        self.packed: Dict[str, Tensor] = {}
        self.global_keys = set()
        for key, t in state.items():
            if key in imap and imap[key] is None:
                self.global_keys.add(key)
                continue
            if t.dim() == 0:
                raise InputError(f"{name}: state {key!r} is 0-dim; give it a leading item dim or "
                                 "declare it global (item_index()[key] = None)")
            if key not in imap:
                if t.shape[0] != n_items:
                    raise InputError(f"{name}: state {key!r} has leading dim {t.shape[0]} but n_items is "
                                     f"{n_items}; declare its item map in item_index()")
                continue
            idx = imap[key]
            if not isinstance(idx, Tensor) or idx.dim() != 1 or idx.dtype.is_floating_point \
                    or idx.dtype.is_complex or idx.dtype == torch.bool:
                raise InputError(f"{name}.item_index()[{key!r}] must be a 1-D integer tensor")
            if idx.shape[0] != t.shape[0]:
                raise InputError(f"{name}.item_index()[{key!r}] has length {idx.shape[0]} but state "
                                 f"{key!r} has leading dim {t.shape[0]}")
            if idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= n_items):
                raise InputError(f"{name}.item_index()[{key!r}] has item ids outside [0, {n_items})")
            self.packed[key] = idx.to(device=t.device, dtype=torch.long)

    def row_mask(self, key: str, active: Tensor) -> Optional[Tensor]:
        """``(N,)`` bool rows of active items for a non-global key (``active`` on its device)."""
        return active[self.packed[key]] if key in self.packed else active

    def bad_items(self, key: str, t: Tensor, n_items: int) -> Optional[Tensor]:
        """``(n_items,)`` bool items with a non-finite entry in ``t`` (``None``: not floating)."""
        if not (t.is_floating_point() or t.is_complex()):
            return None
        bad = ~torch.isfinite(t)
        if key in self.global_keys:
            return bad.any().expand(n_items)
        rows = bad.reshape(t.shape[0], -1).any(dim=1)
        if key not in self.packed:
            return rows
        counts = torch.zeros(n_items, dtype=torch.float32, device=t.device)
        return counts.index_add_(0, self.packed[key], rows.to(torch.float32)) > 0


def _check_state(state: object, name: str, where: str) -> None:
    if not isinstance(state, Mapping) or not state:
        raise InputError(f"{name}.{where} must return a non-empty dict of tensors, "
                         f"got {type(state).__name__}")
    for k, v in state.items():
        if not isinstance(k, str):
            raise InputError(f"{name}.{where}: state keys must be str, got {k!r}")
        if not isinstance(v, Tensor):
            raise InputError(f"{name}.{where}: state {k!r} is a {type(v).__name__}, not a tensor")


def _check_step_output(new: object, old: State, name: str, iteration: int) -> None:
    _check_state(new, name, "step()")
    if set(new) != set(old):
        raise InputError(f"{name}.step() at iteration {iteration} returned keys {sorted(new)}, "
                         f"expected {sorted(old)}")
    for k, v in new.items():
        o = old[k]
        if v.shape != o.shape or v.dtype != o.dtype or v.device != o.device:
            raise InputError(f"{name}.step() at iteration {iteration}: state {k!r} changed from "
                             f"{tuple(o.shape)} {o.dtype} on {o.device} to {tuple(v.shape)} {v.dtype} "
                             f"on {v.device}")


def _per_item(x: Optional[Tensor], n_items: int, what: str, name: str) -> Optional[Tensor]:
    """Validate a ``(n_items,)`` real tensor and bring it to the CPU in float64."""
    if x is None:
        return None
    if not isinstance(x, Tensor):
        x = torch.as_tensor(x)
    if x.shape != (n_items,):
        raise InputError(f"{name}.{what}() must return shape ({n_items},), got {tuple(x.shape)}")
    if x.is_complex():
        raise InputError(f"{name}.{what}() must be real, got {x.dtype}")
    return x.detach().to(device="cpu", dtype=torch.float64)


def _check_finite(state: State, layout: _Layout, active_by_device: "_OnDevice", n_items: int,
                  iteration: int) -> None:
    """Raise :class:`NonFiniteError` naming keys and items if an active item's rows are NaN/inf."""
    # A NaN or inf anywhere makes its tensor's sum non-finite: one sync, and the per-item scan
    # only then (or when a finite sum overflows float32).
    floating = [t for t in state.values() if t.is_floating_point() or t.is_complex()]
    if floating:
        sums = torch.stack([t.detach().sum().abs().float().to(floating[0].device) for t in floating])
        if bool(torch.isfinite(sums).all()):
            return
    flags = []
    keys = []
    for key, t in state.items():
        bad = layout.bad_items(key, t, n_items)
        if bad is not None:
            flags.append(bad & active_by_device(t.device))
            keys.append(key)
    if not flags:
        return
    dev = flags[0].device
    stacked = torch.stack([f.to(dev) for f in flags]).cpu()  # (n_keys, n_items): one sync
    if not bool(stacked.any()):
        return
    parts = []
    for key, row in zip(keys, stacked):
        if bool(row.any()):
            items = torch.nonzero(row).flatten().tolist()
            kind = "global state" if key in layout.global_keys else "state"
            parts.append(f"{kind} {key!r} is NaN/inf for item{'s' if len(items) > 1 else ''} "
                         f"{format_indices(items)}")
    raise NonFiniteError(iteration, "; ".join(parts))


def _check_finite_values(values: Optional[Tensor], active: Tensor, what: str, iteration: int) -> None:
    if values is None:
        return
    bad = ~torch.isfinite(values) & active
    if bool(bad.any()):
        items = torch.nonzero(bad).flatten().tolist()
        raise NonFiniteError(iteration, f"{what} is NaN/inf for items {format_indices(items)}")


class _OnDevice:
    """The active mask, copied lazily to each device that asks for it."""

    def __init__(self, active: Tensor):
        self._by_device: Dict[torch.device, Tensor] = {active.device: active}
        self._src = active

    def __call__(self, device: torch.device) -> Tensor:
        if device not in self._by_device:
            self._by_device[device] = self._src.to(device)
        return self._by_device[device]


def _merge(new: State, old: State, layout: _Layout, active: _OnDevice, all_active: bool) -> State:
    """Rows of active items from ``new``, the others from ``old``; global keys from ``new``."""
    if all_active:
        return dict(new)
    out = {}
    for key, t in new.items():
        if key in layout.global_keys:
            out[key] = t
            continue
        rows = layout.row_mask(key, active(t.device))
        out[key] = torch.where(rows.reshape((-1,) + (1,) * (t.dim() - 1)), t, old[key])
    return out


def _check_settings(max_iter: int, tol: float, time_budget: Optional[float]) -> None:
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 0:
        raise InputError(f"max_iter must be an int >= 0, got {max_iter!r}")
    if not isinstance(tol, (int, float)) or isinstance(tol, bool) or not math.isfinite(tol) or tol < 0:
        raise InputError(f"tol must be a finite number >= 0, got {tol!r}")
    if time_budget is not None and (isinstance(time_budget, bool) or not isinstance(time_budget, (int, float))
                                    or not time_budget > 0):
        raise InputError(f"time_budget must be None or a number of seconds > 0, got {time_budget!r}")


def _resume_state(ckpt: Checkpoint, ref: State, scheme: Scheme, n_items: int) -> State:
    name = _scheme_name(scheme)
    where = f"checkpoint {ckpt.path}" if ckpt.path else "checkpoint"
    if ckpt.scheme != name:
        raise InputError(f"{where} was written by scheme {ckpt.scheme}, not {name}")
    if ckpt.converged.shape != (n_items,):
        raise InputError(f"{where} has {ckpt.converged.shape[0]} items, the scheme has {n_items}")
    if set(ckpt.state) != set(ref):
        raise InputError(f"{where} has state keys {sorted(ckpt.state)}, the scheme {sorted(ref)}")
    out = {}
    for k, r in ref.items():
        c = ckpt.state[k]
        if c.shape != r.shape:
            raise InputError(f"{where}: state {k!r} has shape {tuple(c.shape)}, the scheme's init() "
                             f"{tuple(r.shape)}")
        out[k] = c.to(device=r.device, dtype=r.dtype)
    return out


# --------------------------------------------------------------------------------------------
# the loop
# --------------------------------------------------------------------------------------------

def run(scheme: Scheme, max_iter: int = 1000, tol: float = 1e-6, time_budget: Optional[float] = None,
        progress: bool = True, callbacks: Sequence["Callback"] = (), check_finite: bool = True,
        resume_from: Union[None, str, os.PathLike, Checkpoint] = None, grad: bool = False) -> RunResult:
    """Iterate ``scheme`` until every item converged, ``max_iter``, the time budget or a callback.

    Args:
        scheme: the :class:`~torchsurf.loop.Scheme` to run (``n_items`` items).
        max_iter: last iteration number (counted across resumes: resuming a checkpoint of
            iteration 40 with ``max_iter=100`` runs at most 60 more steps).
        tol: an item freezes once its residual is ``< tol`` (``tol=0``: never by residual).
        time_budget: seconds for this call, checked after each step; ``None``: unlimited.
        progress: show a tqdm bar on stderr; ``False``: the loop prints nothing.
        callbacks: :class:`~torchsurf.loop.Callback` objects, hooks called in order.
        check_finite: raise :class:`~torchsurf.errors.NonFiniteError` when a state tensor,
            residual or energy of an active item turns NaN/inf (``err.iteration``: the step that
            produced it, 0 for ``init()``).
        resume_from: a :class:`Checkpoint` or a checkpoint path to continue from; ``init()``
            is still called (it sets the scheme up and fixes keys, shapes, dtypes, devices).
        grad: run steps with autograd as the caller set it; default ``False`` runs under
            ``torch.no_grad()`` (a step needing autograd can use ``torch.enable_grad()``).

    Returns:
        :class:`RunResult`.

    Raises:
        InputError: bad settings, or a scheme breaking its contract (see :class:`Scheme`).
        NonFiniteError: see ``check_finite``.
    """
    _check_settings(max_iter, tol, time_budget)
    n_items = getattr(scheme, "n_items", None)
    if isinstance(n_items, bool) or not isinstance(n_items, int) or n_items < 0:
        raise InputError(f"{type(scheme).__name__}.n_items must be an int >= 0, got {n_items!r}")
    ckpt = load_checkpoint(resume_from) if isinstance(resume_from, (str, os.PathLike)) else resume_from
    if ckpt is not None and not isinstance(ckpt, Checkpoint):
        raise InputError(f"resume_from must be a Checkpoint or a path, got {type(ckpt).__name__}")
    ctx = contextlib.nullcontext() if grad else torch.no_grad()
    with ctx:
        return _run(scheme, n_items, max_iter, float(tol), time_budget, progress, tuple(callbacks),
                    check_finite, ckpt)


def _run(scheme: Scheme, n_items: int, max_iter: int, tol: float, time_budget: Optional[float],
         progress: bool, callbacks: Tuple["Callback", ...], check_finite: bool,
         ckpt: Optional[Checkpoint]) -> RunResult:
    t0 = time.perf_counter()
    name = type(scheme).__name__
    state = scheme.init()
    layout = _Layout(scheme, state, n_items)
    main = scheme.main_key if scheme.main_key in state else next(iter(state))
    device = state[main].device
    inputs: Tuple[Path, ...] = ()

    if ckpt is None:
        iteration, t_offset = 0, 0.0
        converged = torch.zeros(n_items, dtype=torch.bool)
        iterations = torch.zeros(n_items, dtype=torch.long)
        history = History(n_items, _per_item(scheme.energies(state), n_items, "energies", name))
        if check_finite:
            _check_finite(state, layout, _OnDevice(torch.ones(n_items, dtype=torch.bool, device=device)),
                          n_items, 0)
            _check_finite_values(history.initial_energies, torch.ones(n_items, dtype=torch.bool),
                                 "initial energy", 0)
    else:
        state = _resume_state(ckpt, state, scheme, n_items)
        iteration = ckpt.iteration
        converged, iterations = ckpt.converged.clone().bool(), ckpt.iterations.clone().long()
        history = History.from_state_dict(ckpt.history.state_dict())  # never grow the caller's copy
        t_offset = float(history.times[-1]) if len(history) else 0.0
        if ckpt.path is not None:
            inputs = (ckpt.path,)
    active = ~converged

    def info(res: Optional[Tensor], en: Optional[Tensor]) -> StepInfo:
        return StepInfo(iteration, res, en, active.clone(), converged.clone(), iterations.clone(), history,
                        time.perf_counter() - t0, scheme, inputs, max_iter, tol)

    for cb in callbacks:
        cb.on_start(scheme, state, info(None, None))

    reason: Optional[StopReason] = None
    if not bool(active.any()):
        reason = CONVERGED
    elif iteration >= max_iter:
        reason = MAX_ITER

    bar = tqdm(total=max_iter, initial=iteration, disable=not progress, desc=name, unit="it",
               dynamic_ncols=True)
    try:
        while reason is None:
            iteration += 1
            stepped = active.clone()
            n_active = int(stepped.sum())
            on_dev = _OnDevice(stepped.to(device))
            new = scheme.step(state, on_dev(device))
            _check_step_output(new, state, name, iteration)
            if check_finite:
                _check_finite(new, layout, on_dev, n_items, iteration)
            new = _merge(new, state, layout, on_dev, n_active == n_items)
            res = _per_item(scheme.residuals(new, state), n_items, "residuals", name)
            en = _per_item(scheme.energies(new), n_items, "energies", name) if history.has_energies else None
            if history.has_energies and en is None:
                raise InputError(f"{name}.energies() returned None at iteration {iteration} after "
                                 "returning energies before")
            if check_finite:
                _check_finite_values(res, stepped, "residual", iteration)
                _check_finite_values(en, stepped, "energy", iteration)
            state = new
            nan = torch.tensor(float("nan"), dtype=torch.float64)
            res = torch.where(stepped, res, nan)
            en = None if en is None else torch.where(stepped, en, nan)
            history.append(res, en, stepped, t_offset + time.perf_counter() - t0)
            iterations += stepped.long()
            converged |= stepped & (res < tol)
            active = ~converged

            stop = False
            step_info = info(res, en)
            for cb in callbacks:
                stop = bool(cb.on_step(iteration, state, step_info)) or stop

            n_left = int(active.sum())
            bar.update(1)
            if progress:
                bar.set_postfix_str(f"active {n_left}/{n_items}, max res "
                                    f"{float(res[stepped].max()):.2e}", refresh=False)
            if n_left == 0:
                reason = CONVERGED
            elif stop:
                reason = STOPPED
            elif iteration >= max_iter:
                reason = MAX_ITER
            elif time_budget is not None and time.perf_counter() - t0 >= time_budget:
                reason = TIME_BUDGET
    finally:
        bar.close()

    result = RunResult(state=state, history=history, converged=converged.clone(),
                       iterations=iterations.clone(), stop_reason=reason,
                       elapsed=time.perf_counter() - t0, iteration=iteration)
    logger.debug("%s stopped at iteration %d (%s): %d/%d converged, %.3fs", name, iteration, reason,
                 int(converged.sum()), n_items, result.elapsed)
    for cb in callbacks:
        cb.on_end(result)
    return result


class Runner:
    """The settings of :func:`run` kept in an object: ``Runner(...).run(scheme)`` or ``runner(scheme)``.

    Args: as :func:`run` (``max_iter``, ``tol``, ``time_budget``, ``progress``, ``callbacks``,
    ``check_finite``, ``grad``).
    """

    def __init__(self, max_iter: int = 1000, tol: float = 1e-6, time_budget: Optional[float] = None,
                 progress: bool = True, callbacks: Sequence["Callback"] = (), check_finite: bool = True,
                 grad: bool = False):
        _check_settings(max_iter, tol, time_budget)
        self.max_iter, self.tol, self.time_budget = max_iter, tol, time_budget
        self.progress, self.callbacks, self.check_finite = progress, list(callbacks), check_finite
        self.grad = grad

    def run(self, scheme: Scheme, resume_from: Union[None, str, os.PathLike, Checkpoint] = None) -> RunResult:
        """Run ``scheme`` with these settings; see :func:`run`."""
        return run(scheme, max_iter=self.max_iter, tol=self.tol, time_budget=self.time_budget,
                   progress=self.progress, callbacks=self.callbacks, check_finite=self.check_finite,
                   resume_from=resume_from, grad=self.grad)

    __call__ = run

    def __repr__(self) -> str:
        return (f"Runner(max_iter={self.max_iter}, tol={self.tol}, time_budget={self.time_budget}, "
                f"progress={self.progress}, callbacks={self.callbacks!r}, check_finite={self.check_finite})")
