"""Osmosis on synthetic data: the edge-flux operator, the models' closed-form facts (mass,
steady state, positivity, the explicit stability bound), the kornia gradient convention, the
MATLAB SSIM against an independent scipy computation, applications and batching."""

from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage
import torch
import yaml

from torchsurf.errors import InputError, StabilityError
from torchsurf.loop import run
from torchsurf.osmosis import (
    PRESETS,
    EdgeFlux,
    ExplicitOsmosis,
    LinearOsmosis,
    NonlinearOsmosis,
    SemiImplicitOsmosis,
    canonical_theta,
    central_gradient,
    compact_representation,
    edge_drift_mask,
    evolve,
    grid_edges,
    load_params,
    mse,
    positive,
    psnr,
    remove_shadow,
    ssim,
    thicken,
)

torch.manual_seed(0)


def random_positive(*shape, low=0.1):
    return torch.rand(*shape, dtype=torch.float64) + low


def random_graph(n=30, m=80, seed=1):
    g = torch.Generator().manual_seed(seed)
    p = torch.randint(0, n, (m,), generator=g)
    q = (p + torch.randint(1, n, (m,), generator=g)) % n
    chain = torch.stack([torch.arange(n - 1), torch.arange(1, n)])  # connected
    pairs = torch.cat([torch.stack([p, q]), chain], 1)
    pairs = torch.unique(torch.sort(pairs, 0).values, dim=1)
    return pairs


# ------------------------------------------------------------------ operator


@pytest.mark.parametrize("graph", ["grid", "random"])
def test_edge_flux_operator_properties(graph, device):
    edges, n = (grid_edges(5, 7), 35) if graph == "grid" else (random_graph(), 30)
    flux = EdgeFlux(edges.to(device), n)
    v = random_positive(2, n).to(device)
    c = random_positive(2, edges.shape[1]).to(device)
    theta = canonical_theta(v, edges)
    for k in range(2):
        A = flux.matrix(c[k], theta[k]).to_dense()
        assert A.device == v.device
        off = A - torch.diag(torch.diag(A))
        assert torch.allclose(A.sum(0), torch.zeros_like(A[0]), atol=1e-13)  # column sums
        assert bool((off >= 0).all())
        assert torch.allclose(A @ v[k], torch.zeros_like(A[0]), atol=1e-13)  # A v = 0
        u = random_positive(n).to(device)
        assert torch.allclose(A @ u, flux.apply(u, c[k], theta[k]), atol=1e-13)
        assert torch.allclose(torch.diag(A), flux.diagonal(c[k], theta[k]), atol=1e-14)
    block = flux.matrix(c, theta).to_dense()
    assert torch.allclose(block[:n, :n], flux.matrix(c[0], theta[0]).to_dense())
    assert torch.allclose(block[n:, n:], flux.matrix(c[1], theta[1]).to_dense())
    assert block[:n, n:].abs().max() == 0


def test_edge_flux_is_5_point_laplacian_without_drift():
    flux = EdgeFlux(grid_edges(4, 5), 20)
    E = flux.num_edges
    A = flux.matrix(torch.ones(E, dtype=torch.float64), torch.zeros(E, dtype=torch.float64)).to_dense()
    u = torch.arange(20, dtype=torch.float64).reshape(4, 5) ** 2
    ref = torch.nn.functional.pad(u[None, None], (1, 1, 1, 1), mode="replicate")[0, 0]
    lap = ref[:-2, 1:-1] + ref[2:, 1:-1] + ref[1:-1, :-2] + ref[1:-1, 2:] - 4 * u  # Neumann 5-point
    assert torch.allclose((A @ u.reshape(-1)).reshape(4, 5), lap)


def test_edge_flux_rejects_bad_edges():
    with pytest.raises(InputError, match="itself"):
        EdgeFlux(torch.tensor([[0, 1], [0, 2]]), 3)
    with pytest.raises(InputError, match="outside"):
        EdgeFlux(torch.tensor([[0], [3]]), 3)


def test_edge_rules():
    edges = torch.tensor([[0, 1, 2], [1, 2, 0]])
    active = torch.tensor([True, False, True])
    assert edge_drift_mask(active, edges, "first").tolist() == [True, False, True]
    assert edge_drift_mask(active, edges, "both").tolist() == [False, False, True]
    assert edge_drift_mask(active, edges, "any").tolist() == [True, True, True]
    with pytest.raises(InputError):
        edge_drift_mask(active, edges, "none")


def test_central_gradient_matches_hand_differences():
    x = torch.rand(2, 3, 6, 7, dtype=torch.float64)
    pad = torch.nn.functional.pad(x, (1, 1, 1, 1), mode="replicate")
    dx = (pad[..., 1:-1, 2:] - pad[..., 1:-1, :-2]) / 2
    dy = (pad[..., 2:, 1:-1] - pad[..., :-2, 1:-1]) / 2
    g = central_gradient(x, "replicate")
    assert torch.allclose(g[:, :, 0], dx) and torch.allclose(g[:, :, 1], dy)
    z = central_gradient(x, "rc_zero", h=2.0)
    assert torch.allclose(z[:, :, 0, :, 1:-1], dx[..., 1:-1] / 2) and z[:, :, 0, :, [0, -1]].abs().max() == 0
    assert torch.allclose(z[:, :, 1, 1:-1], dy[..., 1:-1, :] / 2) and z[:, :, 1, [0, -1]].abs().max() == 0


# ------------------------------------------------------------------ models and schemes


def _linear_setup(B=2, C=2, H=9, W=11, device="cpu"):
    v = random_positive(B, C, H, W).to(device)
    u0 = random_positive(B, C, H, W).to(device)
    return LinearOsmosis(v), u0, v


def test_linear_semi_implicit_mean_steady_state_positivity(device):
    model, u0, v = _linear_setup(device=device)
    res = run(SemiImplicitOsmosis(model, u0, tau=1e3, stop="relative"), max_iter=200, tol=1e-13, progress=False)
    u = res.state["u"]
    mean0 = u0.mean((2, 3))
    assert torch.allclose(u.mean((2, 3)), mean0, rtol=1e-10, atol=0)
    steady = (mean0 / v.mean((2, 3)))[..., None, None] * v
    assert torch.allclose(u, steady, rtol=1e-8)
    assert bool(res.converged.all()) and bool((u > 0).all()) and u.device == v.device


def test_explicit_scheme_mass_positivity_and_bound(device):
    model, u0, _ = _linear_setup(B=1, C=1, device=device)
    scheme = ExplicitOsmosis(model, u0, tau=1.0)
    bound = float(scheme.bound(u0).min())
    assert 0.1 < bound <= 0.25 + 1e-12  # |a_ii| <= 2 sum_j c_ij (1 + |theta|) / 2 < 8 on the grid
    ok = ExplicitOsmosis(model, u0, tau=0.99 * bound)
    res = run(ok, max_iter=400, tol=0, progress=False)
    u = res.state["u"]
    assert torch.allclose(u.mean(), u0.mean(), rtol=1e-12) and bool((u > 0).all())
    with pytest.raises(StabilityError, match="step 1.*stability bound"):
        run(ExplicitOsmosis(model, u0, tau=1.01 * bound), max_iter=3, tol=0, progress=False)


def test_nonlinear_explicit_bound_is_rechecked_every_step():
    v = random_positive(1, 1, 8, 8)
    model = NonlinearOsmosis(v, eps=1e-2, g_form="thesis")
    u0 = random_positive(1, 1, 8, 8)
    tau = 0.999 * float(ExplicitOsmosis(model, u0, 1.0).bound(u0))
    with pytest.raises(StabilityError):  # g grows as u smooths: the first step's tau fails later
        run(ExplicitOsmosis(model, u0, tau), max_iter=50, tol=0, progress=False)


@pytest.mark.parametrize("g_form", ["rc", "thesis"])
def test_nonlinear_canonical_drift_mass_and_steady_state(g_form):
    v = random_positive(1, 1, 8, 9)
    u0 = random_positive(1, 1, 8, 9)
    model = NonlinearOsmosis(v, eps=1e-3, g_form=g_form)
    c, theta = model.coefficients(u0)
    assert model.flux.apply(v.flatten(-2), c, theta).abs().max() < 1e-10  # A(u) v = 0 for any u
    res = run(SemiImplicitOsmosis(model, u0, tau=1e3), max_iter=100, tol=1e-12, progress=False)
    u = res.state["u"]
    assert torch.allclose(u.mean(), u0.mean(), rtol=1e-10)
    assert torch.allclose(u, u0.mean() / v.mean() * v, rtol=1e-5)


def test_direct_solves_on_threads_equal_one_thread():
    model, u0, _ = _linear_setup(B=2, C=3, H=6, W=7)
    nonlinear = NonlinearOsmosis(random_positive(2, 3, 6, 7), eps=1e-3)
    threads = torch.get_num_threads()
    try:
        for m in (model, nonlinear):
            torch.set_num_threads(1)
            one = run(SemiImplicitOsmosis(m, u0, 10.0), max_iter=3, tol=0, progress=False).state["u"]
            torch.set_num_threads(3)
            many = run(SemiImplicitOsmosis(m, u0, 10.0), max_iter=3, tol=0, progress=False).state["u"]
            assert torch.equal(one, many)
    finally:
        torch.set_num_threads(threads)


def test_bicgstab_matches_direct(device):
    model, u0, _ = _linear_setup(B=1, C=2, H=6, W=7, device=device)
    a = SemiImplicitOsmosis(model, u0, 10.0)
    b = SemiImplicitOsmosis(model, u0, 10.0, solver="bicgstab", rtol=1e-13)
    ua = run(a, max_iter=3, tol=0, progress=False).state["u"]
    ub = run(b, max_iter=3, tol=0, progress=False).state["u"]
    assert torch.allclose(ua, ub, rtol=1e-9) and ub.device == u0.device


def test_stop_rules():
    _, u0, v = _linear_setup(B=2, C=1)
    steady = (u0.mean((2, 3)) / v.mean((2, 3)))[..., None, None] * v
    params = load_params("shadow-linear").replace(offset=0.0, stop="mse", tol=1e-12, T=1e5, tau=10.0)
    out = evolve(u0, v, None, params, reference=steady, progress=False)
    assert bool(out.run.converged.all()) and out.run.iterations.max() < params.max_steps
    assert float(mse(out.image, steady).max()) < 1e-12
    change = evolve(u0, v, None, params.replace(stop="change", tol=1e-9), progress=False)
    assert bool(change.run.converged.all())
    fixed = evolve(u0, v, None, params.replace(stop="steps", T=50.0), progress=False)
    assert fixed.run.iterations.tolist() == [6, 6]
    with pytest.raises(InputError, match="reference"):
        evolve(u0, v, None, params, progress=False)


def test_bad_inputs_raise_typed_errors():
    v = torch.rand(1, 1, 5, 5, dtype=torch.float64)
    with pytest.raises(InputError, match="> 0"):
        positive(v - 1.0, 0.01)
    with pytest.raises(InputError, match="NaN"):
        positive(torch.full((3, 3), float("nan")), 0.01)
    with pytest.raises(InputError, match="p must"):
        NonlinearOsmosis(v + 1, p=2.0)
    with pytest.raises(InputError, match="band must be"):
        remove_shadow(v, torch.zeros(4, 4, dtype=torch.bool), progress=False)
    with pytest.raises(InputError, match="unknown osmosis parameters"):
        load_params({"tua": 1.0})
    with pytest.raises(InputError, match="must be one of"):
        load_params("shadow", {"model": "cubic"})


# ------------------------------------------------------------------ SSIM, MSE, PSNR


def _ssim_scipy(x, y, volumetric):
    """MATLAB's formula with scipy filters (replicate = mode 'nearest'), channels last."""
    r = np.arange(-5, 6)
    w = np.exp(-r ** 2 / (2 * 1.5 ** 2))
    w /= w.sum()
    axes = (0, 1, 2) if volumetric else (0, 1)

    def filt(a):
        for ax in axes:
            a = scipy.ndimage.correlate1d(a, w, axis=ax, mode="nearest")
        return a

    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mx, my = filt(x), filt(y)
    sx, sy, sxy = filt(x * x) - mx ** 2, filt(y * y) - my ** 2, filt(x * y) - mx * my
    return float((((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (sx + sy + c2))).mean())


@pytest.mark.parametrize("channels", [1, 3])
def test_ssim_matches_independent_reference(channels):
    x = torch.rand(2, channels, 13, 17, dtype=torch.float64)
    y = (x + 0.1 * torch.randn_like(x)).clamp(0, 1)
    got = ssim(x, y)
    for b in range(2):
        xs, ys = x[b].permute(1, 2, 0).numpy(), y[b].permute(1, 2, 0).numpy()
        assert abs(float(got[b]) - _ssim_scipy(xs, ys, channels == 3)) < 1e-12
    assert torch.allclose(ssim(x, x), torch.ones(2, dtype=torch.float64))
    if channels == 3:  # the volumetric score is not the per-channel mean
        per_channel = ssim(x, y, volumetric=False)
        xs, ys = x[0].permute(1, 2, 0).numpy(), y[0].permute(1, 2, 0).numpy()
        assert abs(float(per_channel[0]) - _ssim_scipy(xs, ys, False)) < 1e-12
        assert float((per_channel - got).abs().max()) > 1e-4


def test_ssim_hand_case_constant_images():
    # constant images a, b: sigma = 0, map = (2ab + C1) / (a² + b² + C1) everywhere
    a, b = 0.3, 0.6
    x, y = torch.full((1, 1, 4, 5), a, dtype=torch.float64), torch.full((1, 1, 4, 5), b, dtype=torch.float64)
    c1 = 0.01 ** 2
    assert abs(float(ssim(x, y)) - (2 * a * b + c1) / (a * a + b * b + c1)) < 1e-12


def test_mse_psnr():
    x = torch.zeros(1, 1, 2, 2, dtype=torch.float64)
    y = torch.full_like(x, 0.1)
    assert abs(float(mse(x, y)) - 0.01) < 1e-15 and abs(float(psnr(x, y)) - 20.0) < 1e-10


# ------------------------------------------------------------------ masks, applications, batching


def test_thicken_square_element():
    m = torch.zeros(1, 1, 9, 9, dtype=torch.bool)
    m[..., 4, 4] = True
    assert int(thicken(m, 2).sum()) == 9  # ones(3), centred
    grown = thicken(m, 1)  # ones(2), MATLAB origin (1, 1): the reflected element covers 4..5
    assert grown[0, 0, 4:6, 4:6].all() and int(grown.sum()) == 4
    assert torch.equal(thicken(thicken(m, 2), -2), m)


def shadow_scene(B=1, H=24, W=26, c=0.5):
    """A smooth ramp with a hard shadow of factor c in a square (thesis (6.25))."""
    i, j = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
    clean = (0.3 + 0.4 * j / W + 0.1 * torch.sin(i / 3)).expand(B, 1, H, W).clone()
    clean = clean * (1 + 0.2 * torch.arange(B, dtype=torch.float64))[:, None, None, None]
    shade = torch.ones(1, 1, H, W, dtype=torch.float64)
    shade[..., 6:18, 7:19] = c
    inside = shade < 1
    band = thicken(inside, 2) & ~thicken(inside, -2)  # 2-px band: one pixel on each side of the border
    return clean, clean * shade, band, inside


def test_shadow_removal_balances_and_nonlinear_beats_linear():
    clean, f, band, inside = shadow_scene()
    nl = remove_shadow(f, band, "shadow", progress=False).image
    lin = remove_shadow(f, band, "shadow-linear", progress=False).image

    def ratio(x):  # mean brightness inside / outside the shadow, relative to the clean image
        return float((x / clean)[inside & ~band].mean() / (x / clean)[~inside & ~band].mean())

    assert ratio(f) < 0.51 and abs(ratio(nl) - 1) < 0.06 and abs(ratio(lin) - 1) < 0.06
    assert float(ssim(nl, clean)) > float(ssim(lin, clean)) > float(ssim(f, clean))


def test_batch_equals_one_at_a_time():
    _, f, band, _ = shadow_scene(B=3)
    f = f.expand(3, 3, -1, -1) * torch.tensor([1.0, 0.9, 0.8], dtype=torch.float64)[:, None, None]
    batch = remove_shadow(f, band, "shadow", progress=False).image
    for b in range(3):
        assert torch.equal(batch[b:b + 1], remove_shadow(f[b:b + 1], band, "shadow", progress=False).image)


def test_compact_representation_reconstructs_piecewise_constant_image():
    v = torch.full((1, 1, 20, 22), 0.2, dtype=torch.float64)
    v[..., 5:15, 6:16] = 0.8
    for preset in ("compact", "compact-linear"):
        out = compact_representation(v, None, preset, progress=False)  # Canny edges
        assert float(ssim(out.image, v)) > 0.9999
        assert abs(float(out.image.mean()) - float(v.mean())) < 1e-10  # u0 = mean(v), mass preserved


def test_presets_match_configs():
    configs = Path(__file__).resolve().parents[1] / "configs"
    for name, values in PRESETS.items():
        path = configs / f"osmosis-{name}.yaml"
        assert yaml.safe_load(path.read_text()) == values
        assert load_params(path) == load_params(name)


class _GraphOsmosis:
    """Linear graph osmosis (thesis (5.22), w = 1) on the same EdgeFlux and schemes as images."""

    constant = True

    def __init__(self, v, edges):
        self.v, self.flux = v, EdgeFlux(edges, v.shape[-1])
        self.theta = canonical_theta(v, edges)

    def coefficients(self, u):
        return torch.full_like(self.theta, 2.0), self.theta


@pytest.mark.parametrize("scheme", ["explicit", "semi-implicit"])
def test_graph_osmosis_runs_on_the_same_operator_and_schemes(scheme):
    edges = random_graph()
    v, u0 = random_positive(2, 3, 30), random_positive(2, 3, 30)
    model = _GraphOsmosis(v, edges)
    if scheme == "explicit":
        bound = float(ExplicitOsmosis(model, u0, 1.0).bound(u0).min())
        s, n = ExplicitOsmosis(model, u0, 0.9 * bound), 5000
    else:
        s, n = SemiImplicitOsmosis(model, u0, 1e3), 200
    u = run(s, max_iter=n, tol=1e-13, progress=False).state["u"]
    assert torch.allclose(u.sum(-1), u0.sum(-1), rtol=1e-11)
    assert torch.allclose(u, (u0.mean(-1) / v.mean(-1))[..., None] * v, rtol=1e-7)


def test_image_io_round_trip_and_alpha(tmp_path):
    from PIL import Image

    from torchsurf.osmosis import quantize, read_image, rgb_to_gray, write_image

    x = torch.rand(1, 3, 5, 6, dtype=torch.float64)
    write_image(tmp_path / "x.png", x)
    assert torch.equal(read_image(tmp_path / "x.png"), quantize(x))
    rgba = np.zeros((4, 5, 4), np.uint8)
    rgba[..., 0], rgba[..., 3] = 255, 10  # alpha is ignored, not composited (as MATLAB imread)
    Image.fromarray(rgba).save(tmp_path / "a.png")
    y = read_image(tmp_path / "a.png")
    assert y.shape == (1, 3, 4, 5) and bool((y[:, 0] == 1).all()) and bool((y[:, 1:] == 0).all())
    assert torch.allclose(read_image(tmp_path / "a.png", gray=True), rgb_to_gray(y))
    assert abs(float(rgb_to_gray(y).max()) - 0.298936021293775) < 1e-15
    with pytest.raises(InputError, match="no such image"):
        read_image(tmp_path / "missing.png")
