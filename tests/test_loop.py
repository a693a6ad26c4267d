"""Tests of torchsurf.loop: per-item convergence, freezing, stops, NaN guard, callbacks, checkpoints."""

from __future__ import annotations

import logging
import math
import time

import pytest
import torch

from torchsurf.errors import InputError, NonFiniteError, TorchsurfError
from torchsurf.loop import (Callback, CheckpointCallback, History, LogCallback, Runner, Scheme, item_sum,
                            load_checkpoint, run)

KAPPAS = [2, 5, 10, 40]      # condition numbers -> GD rates rho = 1 - 1/kappa = .5, .8, .9, .975
DIMS = [3, 5, 2, 4]          # unknowns per item (packed, different sizes)
TOL = 1e-6


def expected_iterations(kappas, tol):
    """First k with rho^k < tol, rho = 1 - 1/kappa (the gradient residual is exactly rho^k)."""
    out = []
    for kappa in kappas:
        ratio = math.log(tol) / math.log(1 - 1 / kappa)
        assert abs(ratio - round(ratio)) > 1e-3, "pick tol away from an iteration boundary"
        out.append(math.floor(ratio) + 1)
    return out


class PackedQuadratic(Scheme):
    """Gradient descent on f_i(x) = 1/2 x^T A_i x - b_i^T x, A_i diagonal, packed over items.

    Item i owns DIMS[i] unknowns; A_i = diag(1, kappa_i, ..., kappa_i); step 1/kappa_i. The initial
    error lies along the eigenvalue-1 direction, so the error (and the gradient) shrink by exactly
    rho_i = 1 - 1/kappa_i per step. Integer data make the minimiser exact in floating point.

    State: x (N,) packed (item map `owner`), g0 (n_items,) per item, count (n_items,) per item (the
    step increments it for *every* item), calls () global (number of step calls).
    The step updates every item regardless of `active`, so freezing is the loop's job.
    """

    main_key = "x"

    def __init__(self, kappas=KAPPAS, dims=DIMS, residual="grad", dtype=torch.float64, device="cpu",
                 nan_at=None):
        self.n_items = len(kappas)
        self.residual_kind = residual
        self.nan_at = nan_at  # (iteration, item): write NaN into that item's rows
        dev = torch.device(device)
        self.owner = torch.repeat_interleave(torch.arange(self.n_items), torch.tensor(dims)).to(dev)
        a, xs, x0 = [], [], []
        for i, (kappa, d) in enumerate(zip(kappas, dims)):
            a += [1.0] + [float(kappa)] * (d - 1)
            xs += [0.0] + [float(j + 1 + i) for j in range(d - 1)]   # minimiser, 0 along e_1
            x0 += [float(i + 1)] + [float(j + 1 + i) for j in range(d - 1)]
        self.a = torch.tensor(a, dtype=dtype, device=dev)
        self.x_star = torch.tensor(xs, dtype=dtype, device=dev)
        self.b = self.a * self.x_star
        self.x0 = torch.tensor(x0, dtype=dtype, device=dev)
        self.t = (1.0 / torch.tensor(kappas, dtype=dtype, device=dev))[self.owner]
        self.seen_active = []

    def item_index(self):
        return {"x": self.owner, "calls": None}

    def grad_norm(self, x):
        return item_sum((self.a * x - self.b) ** 2, self.owner, self.n_items).sqrt()

    def init(self):
        x = self.x0.clone()
        return {"x": x, "g0": self.grad_norm(x), "count": torch.zeros(self.n_items, dtype=torch.long,
                                                                      device=x.device),
                "calls": torch.zeros((), dtype=torch.long, device=x.device)}

    def step(self, state, active):
        self.seen_active.append(active.detach().cpu().clone())
        x = state["x"]
        x_new = x - self.t * (self.a * x - self.b)
        calls = state["calls"] + 1
        if self.nan_at is not None and int(calls) == self.nan_at[0]:
            x_new = x_new.clone()
            x_new[self.owner == self.nan_at[1]] = float("nan")
        return {"x": x_new, "g0": state["g0"], "count": state["count"] + 1, "calls": calls}

    def residuals(self, state, prev):
        if self.residual_kind == "grad":
            return self.grad_norm(state["x"]) / state["g0"]
        return super().residuals(state, prev)

    def energies(self, state):
        x = state["x"]
        return item_sum(0.5 * self.a * x * x - self.b * x, self.owner, self.n_items)


def rows(x, owner, i):
    return x[owner == i]


def assert_same(a, b, device):
    """Bitwise equal on the CPU; on CUDA to rounding, since its index_add (the per-item sums) adds
    in no fixed order."""
    tol = 0 if device == "cpu" else 1e-13
    torch.testing.assert_close(a, b, rtol=tol, atol=tol, equal_nan=True)


# ---------------------------------------------------------------------------------------------
# per-item convergence, freezing, history
# ---------------------------------------------------------------------------------------------

def test_per_item_convergence_matches_rate(device):
    scheme = PackedQuadratic(device=device)
    frozen = {}

    class RecordFrozen(Callback):
        def on_step(self, iteration, state, info):
            for i in range(scheme.n_items):
                if info.converged[i] and i not in frozen:
                    frozen[i] = (iteration, rows(state["x"], scheme.owner, i).clone())

    res = run(scheme, max_iter=2000, tol=TOL, progress=False, callbacks=[RecordFrozen()])
    k = expected_iterations(KAPPAS, TOL)
    assert res.stop_reason == "converged"
    assert res.iterations.tolist() == k
    assert res.converged.all()
    assert res.iteration == max(k)
    # the item froze exactly at its iteration and never changed afterwards
    for i in range(scheme.n_items):
        assert frozen[i][0] == k[i]
        assert torch.equal(rows(res.state["x"], scheme.owner, i), frozen[i][1])
    # the step incremented every item's count at every call: frozen rows were restored
    assert res.state["count"].cpu().tolist() == k
    # global tensors take the new value each step
    assert int(res.state["calls"]) == max(k)
    # the step saw the right active set each time (it ran on the state's device)
    assert len(scheme.seen_active) == max(k)
    for it, act in enumerate(scheme.seen_active, start=1):
        assert act.tolist() == [it <= ki for ki in k]
    # converged to the minimiser
    torch.testing.assert_close(res.state["x"], scheme.x_star, atol=1e-5, rtol=0)


def test_history_shapes_nan_pattern_and_energy_decrease(device):
    scheme = PackedQuadratic(device=device)
    res = run(scheme, max_iter=2000, tol=TOL, progress=False)
    h = res.history
    assert res.state["x"].device.type == device and h.residuals.device.type == "cpu"  # history on the host
    k = expected_iterations(KAPPAS, TOL)
    n, iters = len(KAPPAS), max(k)
    assert isinstance(h, History) and len(h) == iters
    assert h.residuals.shape == (iters, n) and h.residuals.dtype == torch.float64
    assert h.energies.shape == (iters, n)
    assert h.active.shape == (iters, n) and h.initial_energies.shape == (n,)
    assert h.times.shape == (iters,) and bool((h.times.diff() >= 0).all())
    assert h.active.sum(0).tolist() == k
    for i in range(n):
        r = h.residuals[:, i]
        assert torch.isfinite(r[: k[i]]).all() and torch.isnan(r[k[i]:]).all()
        # residual is rho^k exactly (up to rounding)
        rho = 1 - 1 / KAPPAS[i]
        expect = torch.tensor([rho ** j for j in range(1, k[i] + 1)], dtype=torch.float64)
        torch.testing.assert_close(r[: k[i]], expect, rtol=1e-9, atol=0)
        assert r[k[i] - 1] < TOL <= r[k[i] - 2]
        e = torch.cat([h.initial_energies[i: i + 1], h.energies[: k[i], i]])
        assert bool((e.diff() < 0).all()), f"energy of item {i} not decreasing"
        assert torch.isnan(h.energies[k[i]:, i]).all()


def test_default_residual_relative_change():
    scheme = PackedQuadratic(residual="default")
    tol = 1e-7
    # analytic: item i has x = (c rho^k, x*_2, ...); ||dx|| = (1-rho) c rho^(k-1), ||x_(k-1)|| below
    expected = []
    for i, (kappa, d) in enumerate(zip(KAPPAS, DIMS)):
        rho, c = 1 - 1 / kappa, float(i + 1)
        s2 = sum(float(j + 1 + i) ** 2 for j in range(d - 1))
        kk = 1
        while True:
            r = (1 - rho) * c * rho ** (kk - 1) / math.sqrt(s2 + (c * rho ** (kk - 1)) ** 2)
            if r < tol:
                assert r < tol * (1 - 1e-6)
                break
            assert r > tol * (1 + 1e-6)
            kk += 1
        expected.append(kk)
    res = run(scheme, max_iter=5000, tol=tol, progress=False)
    assert res.iterations.tolist() == expected
    assert res.stop_reason == "converged"


def test_max_iter_stop(device):
    res = run(PackedQuadratic(device=device), max_iter=30, tol=TOL, progress=False)
    assert res.stop_reason == "max_iter"
    assert res.iteration == 30 and len(res.history) == 30
    assert res.iterations.tolist() == [20, 30, 30, 30]
    assert res.converged.tolist() == [True, False, False, False]


def test_max_iter_zero_returns_initial_state():
    scheme = PackedQuadratic()
    res = run(scheme, max_iter=0, progress=False)
    assert res.stop_reason == "max_iter" and res.iteration == 0 and len(res.history) == 0
    assert torch.equal(res.state["x"], scheme.x0) and scheme.seen_active == []


class Sleepy(Scheme):
    n_items = 2

    def init(self):
        return {"x": torch.ones(2, 3)}

    def step(self, state, active):
        time.sleep(0.01)
        return {"x": state["x"] * 0.999}


def test_time_budget_stop():
    # max_iter bounds the test at ~5 s if the budget were ignored; the budget stops it after ~5 steps
    res = run(Sleepy(), max_iter=500, tol=0.0, time_budget=0.05, progress=False)
    assert res.stop_reason == "time_budget"
    assert 1 <= res.iteration < 500
    assert res.elapsed >= 0.05
    assert not res.converged.any()


def test_runner_class_matches_function():
    a = run(PackedQuadratic(), max_iter=40, tol=TOL, progress=False)
    b = Runner(max_iter=40, tol=TOL, progress=False).run(PackedQuadratic())
    assert a.iterations.tolist() == b.iterations.tolist() and a.stop_reason == b.stop_reason
    assert torch.equal(a.state["x"], b.state["x"])


# ---------------------------------------------------------------------------------------------
# non-finite guard
# ---------------------------------------------------------------------------------------------

class Geometric(Scheme):
    """x_k = g^k x_0 in float32 per item; item 1 grows by 10 and overflows."""

    n_items = 3

    def __init__(self, device="cpu"):
        self.device = device

    def init(self):
        return {"x": torch.ones(3, 2, dtype=torch.float32, device=self.device)}

    def step(self, state, active):
        g = torch.tensor([1.0, 10.0, 1.0], dtype=torch.float32, device=self.device)[:, None]
        return {"x": state["x"] * g}


def test_nan_guard_geometric_overflow_iteration(device):
    fmax = torch.finfo(torch.float32).max
    expected = math.floor(math.log10(fmax)) + 1        # first k with 10^k > float32 max
    assert expected == 39
    with pytest.raises(NonFiniteError) as ei:
        run(Geometric(device), max_iter=1000, tol=1e-6, progress=False)
    err = ei.value
    assert err.iteration == expected
    assert "'x'" in str(err) and "item 1" in str(err)
    assert isinstance(err, TorchsurfError)


def test_nan_injected_at_iteration_7_names_packed_item(device):
    with pytest.raises(NonFiniteError) as ei:
        run(PackedQuadratic(nan_at=(7, 2), device=device), max_iter=100, progress=False)
    assert ei.value.iteration == 7
    assert "item 2" in str(ei.value) and "'x'" in str(ei.value)


def test_nan_in_frozen_item_is_discarded(device):
    # item 0 freezes at 20; the scheme writes NaN into its rows at 25: not an error, not kept
    scheme = PackedQuadratic(nan_at=(25, 0), device=device)
    res = run(scheme, max_iter=30, tol=TOL, progress=False)
    assert torch.isfinite(res.state["x"]).all()
    ref = run(PackedQuadratic(device=device), max_iter=30, tol=TOL, progress=False)
    assert_same(res.state["x"], ref.state["x"], device)


def test_check_finite_off_does_not_raise(device):
    scheme = PackedQuadratic(nan_at=(7, 2), device=device)
    res = run(scheme, max_iter=10, progress=False, check_finite=False)
    assert torch.isnan(rows(res.state["x"], scheme.owner, 2)).all()
    assert not res.converged[2]
    assert res.stop_reason == "max_iter"


def test_nan_initial_state_is_iteration_0():
    class BadInit(Sleepy):
        def init(self):
            x = torch.ones(2, 3)
            x[1, 2] = float("inf")
            return {"x": x}

    with pytest.raises(NonFiniteError) as ei:
        run(BadInit(), progress=False)
    assert ei.value.iteration == 0 and "item 1" in str(ei.value)


# ---------------------------------------------------------------------------------------------
# contract violations
# ---------------------------------------------------------------------------------------------

def test_bad_settings_and_contract_violations():
    with pytest.raises(InputError):
        run(PackedQuadratic(), max_iter=-1, progress=False)
    with pytest.raises(InputError):
        run(PackedQuadratic(), tol=-1.0, progress=False)
    with pytest.raises(InputError):
        run(PackedQuadratic(), time_budget=0, progress=False)

    class WrongLead(Sleepy):
        def init(self):
            return {"x": torch.ones(3, 3)}          # n_items is 2, no item map
    with pytest.raises(InputError, match="leading dim"):
        run(WrongLead(), progress=False)

    class WrongIndex(Sleepy):
        def item_index(self):
            return {"x": torch.tensor([0, 1, 1])}   # x has 2 rows
    with pytest.raises(InputError, match="length"):
        run(WrongIndex(), progress=False)

    class OutOfRange(Sleepy):
        def item_index(self):
            return {"x": torch.tensor([0, 5])}
    with pytest.raises(InputError, match="outside"):
        run(OutOfRange(), progress=False)

    class ShapeChange(Sleepy):
        def step(self, state, active):
            return {"x": state["x"][:, :2]}
    with pytest.raises(InputError, match="changed"):
        run(ShapeChange(), progress=False)

    class BadResidual(Sleepy):
        def step(self, state, active):
            return {"x": state["x"] * 0.5}

        def residuals(self, state, prev):
            return torch.zeros(3)
    with pytest.raises(InputError, match="residuals"):
        run(BadResidual(), progress=False)


# ---------------------------------------------------------------------------------------------
# callbacks
# ---------------------------------------------------------------------------------------------

class Counter(Callback):
    def __init__(self, stop_at=None):
        self.starts = self.ends = 0
        self.steps = []
        self.stop_at = stop_at
        self.result = None

    def on_start(self, scheme, state, info):
        self.starts += 1

    def on_step(self, iteration, state, info):
        self.steps.append(iteration)
        assert info.residuals.shape == (scheme_n_items(info),)
        return self.stop_at is not None and iteration >= self.stop_at

    def on_end(self, result):
        self.ends += 1
        self.result = result


def scheme_n_items(info):
    return info.scheme.n_items


def test_callbacks_called_right_number_of_times():
    a, b = Counter(), Counter()
    res = run(PackedQuadratic(), max_iter=45, tol=TOL, progress=False, callbacks=[a, b])
    for c in (a, b):
        assert (c.starts, c.ends) == (1, 1)
        assert c.steps == list(range(1, 46))
        assert c.result is res


def test_callback_stops_run():
    stopper, after = Counter(stop_at=5), Counter()
    res = run(PackedQuadratic(), max_iter=100, progress=False, callbacks=[stopper, after])
    assert res.stop_reason == "stopped by callback"
    assert res.iteration == 5 and len(res.history) == 5
    assert after.steps == [1, 2, 3, 4, 5]        # later callbacks still see the stopping step


def test_log_callback(caplog):
    caplog.set_level(logging.INFO, logger="torchsurf.loop")
    run(PackedQuadratic(), max_iter=35, tol=TOL, progress=False, callbacks=[LogCallback(every=10)])
    msgs = [r.getMessage() for r in caplog.records if r.name == "torchsurf.loop"]
    assert len(msgs) == 1 + 3 + 1
    assert msgs[1].startswith("iteration 10:") and "residuals [" in msgs[1] and "energies [" in msgs[1]
    assert "max_iter" in msgs[-1]


def test_quiet_mode_prints_nothing(capsys):
    run(PackedQuadratic(), max_iter=50, tol=TOL, progress=False)
    out, err = capsys.readouterr()
    assert out == "" and err == ""
    run(PackedQuadratic(), max_iter=50, tol=TOL, progress=True)
    out, err = capsys.readouterr()
    assert err != ""                             # the bar goes to stderr when progress is on


# ---------------------------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------------------------

def test_checkpoint_every_n_steps(tmp_path):
    cb = CheckpointCallback(tmp_path / "ckpt_{iteration:04d}.pt", every=25)
    res = run(PackedQuadratic(), max_iter=130, tol=TOL, progress=False, callbacks=[cb])
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"ckpt_{k:04d}.pt" for k in (25, 50, 75, 100, 125)]   # no temporaries left
    assert [p.name for p in cb.written] == names
    ck = load_checkpoint(tmp_path / "ckpt_0050.pt")
    assert ck.iteration == 50 and len(ck.history) == 50
    assert ck.iterations.tolist() == [20, 50, 50, 50]
    assert ck.state["x"].device.type == "cpu"
    torch.testing.assert_close(ck.history.residuals, res.history.residuals[:50], rtol=0, atol=0,
                               equal_nan=True)


def test_checkpoint_fixed_path_replaced_and_protected(tmp_path):
    path = tmp_path / "ckpt.pt"
    run(PackedQuadratic(), max_iter=30, progress=False, callbacks=[CheckpointCallback(path, every=10)])
    assert load_checkpoint(path).iteration == 30
    # existing file from an earlier run: refused before any step without overwrite=True
    scheme = PackedQuadratic()
    with pytest.raises(InputError, match="exists"):
        run(scheme, max_iter=30, progress=False, callbacks=[CheckpointCallback(path, every=10)])
    assert scheme.seen_active == []
    # the checkpoint resumed from is an input: never written over, even with overwrite=True
    with pytest.raises(InputError, match="input"):
        run(PackedQuadratic(), max_iter=60, progress=False, resume_from=path,
            callbacks=[CheckpointCallback(path, every=10, overwrite=True)])
    assert load_checkpoint(path).iteration == 30


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "ckpt.pt"
    run(PackedQuadratic(), max_iter=10, progress=False, callbacks=[CheckpointCallback(path, every=10)])
    real_save = torch.save

    def broken_save(obj, f, *args, **kwargs):
        with open(f, "wb") as fh:
            fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        run(PackedQuadratic(), max_iter=20, progress=False,
            callbacks=[CheckpointCallback(path, every=20, overwrite=True)])
    monkeypatch.setattr(torch, "save", real_save)
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.pt"]
    assert load_checkpoint(path).iteration == 10


def test_resume_gives_same_result_as_uninterrupted(tmp_path, device):
    full = run(PackedQuadratic(device=device), max_iter=600, tol=TOL, progress=False)
    path = tmp_path / "ckpt.pt"
    part = run(PackedQuadratic(device=device), max_iter=600, tol=TOL, progress=False,
               callbacks=[CheckpointCallback(path, every=50), Counter(stop_at=120)])
    assert part.stop_reason == "stopped by callback" and load_checkpoint(path).iteration == 100

    scheme = PackedQuadratic(device=device)
    resumed = run(scheme, max_iter=600, tol=TOL, progress=False, resume_from=path)
    assert len(scheme.seen_active) == full.iteration - 100      # only the remaining steps ran
    assert resumed.stop_reason == full.stop_reason == "converged"
    assert resumed.iteration == full.iteration
    assert resumed.iterations.tolist() == full.iterations.tolist()
    assert resumed.converged.tolist() == full.converged.tolist()
    for key in full.state:
        assert resumed.state[key].device == full.state[key].device
        assert_same(resumed.state[key], full.state[key], device)
    for name in ("residuals", "energies", "active"):
        assert_same(getattr(resumed.history, name), getattr(full.history, name), device)
    assert len(resumed.history.times) == full.iteration

    # a Checkpoint object works too, and max_iter counts across the resume
    ck = load_checkpoint(path)
    short = run(PackedQuadratic(device=device), max_iter=130, tol=TOL, progress=False, resume_from=ck)
    assert short.iteration == 130 and short.stop_reason == "max_iter" and len(short.history) == 130
    assert len(ck.history) == 100 and ck.iteration == 100          # the checkpoint is not mutated
    again = run(PackedQuadratic(device=device), max_iter=600, tol=TOL, progress=False, resume_from=ck)
    assert_same(again.state["x"], full.state["x"], device)
    assert len(again.history) == full.iteration


def test_resume_rejects_other_scheme(tmp_path):
    path = tmp_path / "ckpt.pt"
    run(PackedQuadratic(), max_iter=10, progress=False, callbacks=[CheckpointCallback(path, every=10)])
    with pytest.raises(InputError, match="scheme"):
        run(Sleepy(), max_iter=20, progress=False, resume_from=path)
    with pytest.raises(InputError, match="items"):
        run(PackedQuadratic(kappas=[2, 5], dims=[3, 5]), max_iter=20, progress=False, resume_from=path)
    with pytest.raises(InputError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError):
        load_checkpoint(tmp_path / "junk.pt")


def test_image_batch_per_item_state(device):
    """Images (B, C, H, W) are per-item state: explicit heat flow with kornia's Laplacian filter
    converges per image, and a frozen image keeps the value it froze with."""
    import kornia

    from torchsurf.loop import Scheme, run

    class Heat(Scheme):
        main_key = "u"

        def __init__(self, images, tau):
            self.images, self.tau, self.n_items = images, tau, images.shape[0]

        def init(self):
            return {"u": self.images.clone()}

        def step(self, state, active):
            u = state["u"]
            lap = kornia.filters.laplacian(u, kernel_size=3, border_type="replicate", normalized=False)
            return {"u": u + self.tau * lap}

    g = torch.Generator().manual_seed(0)
    smooth = torch.linspace(0, 1, 16, dtype=torch.float64).expand(1, 1, 16, 16).clone()
    rough = torch.rand(1, 1, 16, 16, generator=g, dtype=torch.float64)
    images = torch.cat([smooth + 0.01 * rough, rough]).to(device)
    res = run(Heat(images, 0.05), max_iter=2000, tol=1e-3, progress=False)  # stable: tau <= 1/8
    assert res.converged.all() and res.iterations[0] != res.iterations[1]
    alone = run(Heat(images[1:], 0.05), max_iter=2000, tol=1e-3, progress=False)
    assert alone.iterations[0] == res.iterations[1]
    assert_same(alone.state["u"][0], res.state["u"][1], device)  # cuDNN may pick another kernel for one image
    u = res.state["u"]
    assert u.shape == images.shape
    assert torch.allclose(u.mean(dim=(1, 2, 3)), images.mean(dim=(1, 2, 3)), atol=1e-9)  # Neumann: mean kept
