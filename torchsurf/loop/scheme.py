"""The :class:`Scheme` contract that every iterative method of torchsurf implements.

A scheme iterates ``n_items`` independent problems at once (the meshes of a packed batch, the
images of an image batch, the columns of an eigen-solve...). Its iterate is a *state*: a dict of
tensors. Each state tensor is attached to the items along its leading dimension, in one of
three ways, declared by :meth:`Scheme.item_index`:

* **per item** (the default): leading dim == ``n_items``, row ``i`` belongs to item ``i``;
  e.g. images ``(B, C, H, W)`` or per-mesh scalars ``(B,)``;
* **packed**: a long tensor ``item_index[key]`` of shape ``(N,)`` maps row ``r`` of the tensor
  (leading dim ``N``) to its item; e.g. packed vertices ``(sum V_i, 3)`` with the batch's
  ``vert_to_mesh`` map;
* **global** (``item_index[key] = None``): not attached to any item (a shared step size, a call
  counter); the loop always takes the scheme's new value, so it must not carry per-item data.

The loop (:func:`torchsurf.loop.run`) owns the bookkeeping: it freezes items whose residual fell
below ``tol`` by merging old and new state row by row, so a scheme may compute every item in
every step and still never changes a converged item.

Example (gradient descent on packed per-item quadratics)::

    class GD(Scheme):
        main_key = "x"

        def __init__(self, A, b, owner, n_items, t):
            self.A, self.b, self.owner, self.n_items, self.t = A, b, owner, n_items, t

        def item_index(self):
            return {"x": self.owner}            # x: (N,), owner: (N,) long in [0, n_items)

        def init(self):
            return {"x": torch.zeros_like(self.b)}

        def step(self, state, active):
            x = state["x"]
            return {"x": x - self.t * (self.A * x - self.b)}

        def energies(self, state):               # (n_items,)
            x = state["x"]
            return item_sum(0.5 * self.A * x * x - self.b * x, self.owner, self.n_items)
"""

from __future__ import annotations

from typing import Dict, Mapping, Optional

import torch
from torch import Tensor

from ..errors import InputError

State = Dict[str, Tensor]
"""A scheme's iterate: state key -> tensor, batched over items (see the module docstring)."""

ItemIndex = Mapping[str, Optional[Tensor]]
"""state key -> ``(N,)`` long item map, or ``None`` for a global tensor; missing key: per item."""


def item_sum(x: Tensor, index: Optional[Tensor], n_items: int) -> Tensor:
    """Sum ``x`` over everything but the items.

    Args:
        x: ``(N, ...)`` tensor; row ``r`` belongs to item ``index[r]`` (or to item ``r``).
        index: ``(N,)`` long item map, or ``None`` when ``N == n_items``.
        n_items: number of items.

    Returns:
        ``(n_items,)`` per-item sums (items without rows get 0), dtype of ``x``.
    """
    rows = x.reshape(x.shape[0], -1).sum(dim=1) if x.dim() > 0 else x.reshape(1)
    if index is None:
        if rows.shape[0] != n_items:
            raise InputError(f"item_sum: leading dim {rows.shape[0]} != n_items {n_items} and no index")
        return rows
    out = torch.zeros(n_items, dtype=rows.dtype, device=rows.device)
    return out.index_add_(0, index.to(rows.device), rows)


def item_median(x: Tensor, index: Tensor, n_items: int) -> Tensor:
    """``(n_items,)`` per-item (lower) median of ``x`` ``(N,)`` (every item must own a row): one
    stable sort by value, then one by item, so each item's values lie sorted in one run."""
    order = torch.argsort(x, stable=True)
    order = order[torch.argsort(index[order], stable=True)]
    counts = torch.bincount(index, minlength=n_items)
    return x[order[torch.cumsum(counts, 0) - counts + (counts - 1) // 2]]


def item_norm(x: Tensor, index: Optional[Tensor], n_items: int) -> Tensor:
    """Per-item Euclidean (Frobenius) norm of ``x`` ``(N, ...)``; returns ``(n_items,)`` float64.

    Squares are accumulated in float64 (float32 on MPS), so a finite float32 or half iterate
    never overflows here.
    """
    mag = x.abs() if x.is_complex() else x
    acc = torch.float32 if x.device.type == "mps" else torch.float64  # MPS has no float64
    return item_sum(mag.to(acc).square(), index, n_items).sqrt()


def relative_change(new: Tensor, old: Tensor, index: Optional[Tensor], n_items: int) -> Tensor:
    """``||new - old|| / ||old||`` per item, ``(n_items,)`` float64.

    The denominator is floored at the smallest normal number, so an item at exactly zero that
    does not move gets 0, and one that leaves zero gets a huge (finite or inf) residual.
    """
    diff = item_norm(new - old, index, n_items)
    ref = item_norm(old, index, n_items)
    return diff / ref.clamp_min(torch.finfo(ref.dtype).tiny)


class Scheme:
    """Base class of a batched iterative method run by :func:`torchsurf.loop.run`.

    Subclasses set ``n_items`` (int, usually in ``__init__``) and implement :meth:`init` and
    :meth:`step`; :meth:`item_index`, :meth:`residuals` and :meth:`energies` have defaults.

    Everything a later step depends on must live in the state dict (not in attributes changed by
    :meth:`step`): that is what the loop freezes per item, checkpoints and resumes. Steps run
    under ``torch.no_grad()`` unless ``run(..., grad=True)``.

    Attributes:
        n_items: number of independent items iterated together.
        main_key: state key used by the default :meth:`residuals`; ``None``: the first key of
            the state returned by :meth:`init`.
    """

    n_items: int
    main_key: Optional[str] = None

    def init(self) -> State:
        """Return the initial state (dict of tensors batched over ``n_items`` items).

        Called once per run, also when resuming (the checkpoint's state then replaces the
        returned one, which still fixes keys, shapes, dtypes and devices).
        """
        raise NotImplementedError(f"{type(self).__name__}.init")

    def step(self, state: State, active: Tensor) -> State:
        """One iteration: return the next state (same keys and shapes; do not modify ``state``
        in place -- the loop keeps it as the previous iterate).

        Args:
            state: current state.
            active: ``(n_items,)`` bool, on the device of the main state tensor: items still
                iterating. A scheme may skip inactive items or compute them anyway; the loop
                restores their rows from ``state`` afterwards.
        """
        raise NotImplementedError(f"{type(self).__name__}.step")

    def item_index(self) -> ItemIndex:
        """How state tensors map to items: ``{key: (N,) long tensor or None}``.

        Keys not listed are per item (leading dim ``n_items``). Default: ``{}`` (all per item).
        Called once per run; return tensors the scheme keeps (do not rebuild each call).
        """
        return {}

    def residuals(self, state: State, prev: State) -> Tensor:
        """Per-item convergence measure ``(n_items,)``; an item freezes once it is ``< tol``.

        Default: relative change ``||x_k+1 - x_k|| / ||x_k||`` of ``state[main_key]``.
        """
        key = self.main_key if self.main_key is not None else next(iter(state))
        if key not in state:
            raise InputError(f"{type(self).__name__}.main_key {key!r} is not a state key "
                             f"(keys: {sorted(state)})")
        index_map = self.item_index()
        if key in index_map and index_map[key] is None:
            raise InputError(f"{type(self).__name__}: main state {key!r} is global (item_index None); "
                             "override residuals() or choose a per-item main_key")
        return relative_change(state[key], prev[key], index_map.get(key), self.n_items)

    def energies(self, state: State) -> Optional[Tensor]:
        """Optional per-item objective ``(n_items,)`` recorded in the history; default ``None``."""
        return None
