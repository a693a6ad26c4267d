"""Tests of torchsurf.plot: mesh renders and convergence plots (PNG, Agg, atomic, validated)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from torchsurf.errors import InputError
from torchsurf.loop import History, Scheme, run
from torchsurf.plot import plot_convergence, render_mesh


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def pixels(path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.float64)


def png_size(path):
    with Image.open(path) as im:
        assert im.format == "PNG"
        return im.size


# ---------------------------------------------------------------------------------------------
# render_mesh
# ---------------------------------------------------------------------------------------------

def test_render_plain_size_not_blank_and_shaded(sphere, tmp_path):
    v, f = sphere
    out = render_mesh(v, f, tmp_path / "plain.png", size=(320, 240))
    assert out.exists() and png_size(out) == (320, 240)
    img = pixels(out)
    assert img.var() > 100.0                                  # not a blank canvas
    assert np.allclose(img[0, 0], 255) and np.allclose(img[-1, -1], 255)  # white background corners
    gray = img.mean(axis=2)
    disk = gray < 250
    assert 0.3 < disk.mean() < 0.8                            # a disk covers the middle
    assert disk[120, 160]
    # Lambert shading, light from the upper left: that side of the disk is brighter
    h, w = gray.shape
    yy, xx = np.mgrid[0:h, 0:w]
    upper_left = disk & (yy < h / 2) & (xx < w / 2)
    lower_right = disk & (yy > h / 2) & (xx > w / 2)
    assert gray[upper_left].mean() > gray[lower_right].mean() + 20
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temporary left


def test_render_field_differs_and_accepts_torch(sphere, tmp_path):
    v, f = sphere
    plain = render_mesh(v, f, tmp_path / "plain.png", size=(300, 300))
    field = render_mesh(v, f, tmp_path / "field.png", values=v[:, 2], size=(300, 300))
    assert png_size(field) == (300, 300)
    a, b = pixels(plain), pixels(field)
    assert np.abs(a - b).mean() > 5.0
    # coloured by the field: saturated colours appear (plain render is grey-blue)
    assert (b.max(axis=2) - b.min(axis=2)).max() > 100
    # torch tensors give the same picture as numpy arrays
    t = render_mesh(torch.tensor(v), torch.tensor(f), tmp_path / "torch.png",
                    values=torch.tensor(v[:, 2]), size=(300, 300))
    assert np.array_equal(pixels(t), b)
    # per-face values, no colorbar, culling, title: all render
    fv = np.arange(f.shape[0], dtype=float)
    c = render_mesh(v, f, tmp_path / "face.png", values=fv, colorbar=False, cull_backfaces=True,
                    title="faces", view=(90, 0), cmap="magma", size=(200, 160))
    assert png_size(c) == (200, 160) and pixels(c).var() > 100.0


def test_render_nan_values_and_constant_field(sphere, tmp_path):
    v, f = sphere
    vals = v[:, 0].copy()
    vals[:5] = np.nan
    render_mesh(v, f, tmp_path / "nan.png", values=vals, size=(200, 200))
    render_mesh(v, f, tmp_path / "const.png", values=np.ones(len(v)), size=(200, 200))
    assert pixels(tmp_path / "nan.png").var() > 100.0


def test_render_does_not_overwrite(sphere, tmp_path):
    v, f = sphere
    path = tmp_path / "mesh.png"
    render_mesh(v, f, path, size=(100, 100))
    before = path.read_bytes()
    with pytest.raises(InputError, match="exists"):
        render_mesh(v, f, path, values=v[:, 0], size=(100, 100))
    assert path.read_bytes() == before
    render_mesh(v, f, path, values=v[:, 0], size=(100, 100), overwrite=True)
    assert path.read_bytes() != before


def test_render_bad_inputs(sphere, tmp_path):
    v, f = sphere
    p = tmp_path / "bad.png"
    bad = [
        dict(vertices=v[:, :2], faces=f),                                     # (V, 2)
        dict(vertices=v, faces=f[:, :2]),                                     # (F, 2)
        dict(vertices=v, faces=f.astype(np.float64)),                         # float faces
        dict(vertices=v, faces=np.vstack([f, [[0, 1, len(v)]]])),             # index == V
        dict(vertices=v, faces=np.vstack([f, [[0, -1, 2]]])),                 # negative index
        dict(vertices=v, faces=f, values=np.zeros(len(v) + 1)),               # neither V nor F
        dict(vertices=v, faces=f, values=np.zeros((len(v), 2))),              # 2-D values
        dict(vertices=v, faces=f, values=np.zeros(len(f)), values_on="vertex"),
        dict(vertices=np.where(np.arange(len(v))[:, None] == 3, np.nan, v), faces=f),
        dict(vertices=v, faces=f, view=(1, 2, 3)),
        dict(vertices=v, faces=f, light=(0, 0, 0)),
        dict(vertices=v, faces=f, values=v[:, 0], cmap="no-such-map"),
        dict(vertices=v, faces=f, size=(0, 100)),
        dict(vertices=v, faces=f[:0]),                                        # no faces
    ]
    for kw in bad:
        with pytest.raises(InputError):
            render_mesh(path=p, **kw)
    with pytest.raises(InputError, match="png"):
        render_mesh(v, f, tmp_path / "mesh.jpg")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# plot_convergence
# ---------------------------------------------------------------------------------------------

def make_history(n_items=3, iters=40, energies=True) -> History:
    rates = np.linspace(0.5, 0.9, n_items)
    h = History(n_items, torch.full((n_items,), 10.0, dtype=torch.float64) if energies else None)
    for k in range(1, iters + 1):
        act = torch.tensor([rates[i] ** k > 1e-8 or k == 1 for i in range(n_items)])
        r = torch.tensor(rates ** k)
        e = torch.tensor(10 * rates ** k + np.arange(n_items))
        nan = torch.tensor(float("nan"), dtype=torch.float64)
        h.append(torch.where(act, r, nan), torch.where(act, e, nan) if energies else None, act, 0.01 * k)
    return h


def test_plot_convergence_png(tmp_path):
    h = make_history()
    out = plot_convergence(h, tmp_path / "conv.png", tol=1e-6, size=(800, 300), title="t")
    assert png_size(out) == (800, 300)
    assert pixels(out).var() > 100.0
    gap = plot_convergence(h, tmp_path / "gap.png", energy="gap", size=(800, 300))
    assert np.abs(pixels(gap) - pixels(out)).mean() > 1.0
    # no energies: residual panel only; many items: no legend, still fine
    one = plot_convergence(make_history(energies=False), tmp_path / "res.png", size=(400, 300))
    assert png_size(one) == (400, 300)
    many = plot_convergence(make_history(n_items=25, iters=10), tmp_path / "many.png", items=range(0, 25, 2))
    assert png_size(many) == (1000, 420)


class Halving(Scheme):
    n_items = 2

    def init(self):
        return {"x": torch.tensor([[1.0, 2.0], [3.0, 4.0]])}

    def step(self, state, active):
        return {"x": state["x"] * 0.5 + 1.0}

    def energies(self, state):
        return (state["x"] - 2.0).square().sum(1)


def test_plot_convergence_from_run_result_and_errors(tmp_path):
    res = run(Halving(), max_iter=50, tol=1e-8, progress=False)
    out = plot_convergence(res, tmp_path / "run.png")
    assert png_size(out) == (1000, 420)
    before = out.read_bytes()
    with pytest.raises(InputError, match="exists"):
        plot_convergence(res, out)
    assert out.read_bytes() == before
    plot_convergence(res, out, overwrite=True, energy="gap")
    with pytest.raises(InputError):
        plot_convergence(res, tmp_path / "x.png", items=[5])
    with pytest.raises(InputError):
        plot_convergence({"residuals": 1}, tmp_path / "x.png")
    with pytest.raises(InputError):
        plot_convergence(res, tmp_path / "x.png", energy="nope")
    # an empty history still gives a (labelled) figure
    empty = run(Halving(), max_iter=0, progress=False)
    assert png_size(plot_convergence(empty, tmp_path / "empty.png", size=(300, 200))) == (300, 200)


def test_view_facing_looks_down_the_region_normal():
    from torchsurf.plot import view_facing
    from torchsurf.structures import Meshes, icosphere

    mesh = Meshes(*icosphere(2))
    v = mesh.verts_packed()
    for direction, expected in (((0.0, 0.0, 1.0), (90.0, None)), ((1.0, 0.0, 0.0), (0.0, 0.0)),
                                ((0.0, -1.0, 0.0), (0.0, -90.0))):
        cap = (v @ v.new_tensor(direction)) > 0.8
        elev, azim = view_facing(mesh, cap)
        assert abs(elev - expected[0]) < 1.0
        assert expected[1] is None or abs(azim - expected[1]) < 1.0
    assert view_facing(mesh, torch.zeros(v.shape[0], dtype=torch.bool)) == (25.0, -60.0)
