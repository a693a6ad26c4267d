"""Mesh inpainting by osmosis on NCC (thesis Algorithm 6, spec ch. 7 §2)."""

import json

import numpy as np
import pytest
import torch
from conftest import MESH_DIR

from torchsurf import Meshes, grid, icosphere
from torchsurf.cli import main
from torchsurf.descriptors import normal_controlled_coordinates
from torchsurf.errors import InputError, MeshError
from torchsurf.meshosmosis import InpaintParams, inpaint_mesh, load_inpaint_params
from torchsurf.meshosmosis.inpaint import inpaint_drift, ncc_offset, roi_hausdorff
from torchsurf.meshosmosis.inpaint_region import (
    damage_patch,
    dilate,
    outer_rim,
    ring_distance,
)
from torchsurf.ops import mesh_graph
from torchsurf.osmosis.graph import graph_steady_state
from torchsurf.restoration.holes import cut_hole


@pytest.fixture(scope="module")
def sphere():
    return Meshes(*icosphere(4))


def _shared(name):
    path = MESH_DIR / name
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return Meshes.load(path)


@pytest.fixture(scope="module")
def fandisk():
    return _shared("fandisk.obj")


@pytest.fixture(scope="module")
def bunny():
    return _shared("stanford-bunny.obj")


def _ratio(mesh, center, kind, amplitude, **params):
    damaged, roi = damage_patch(mesh, center, 5, kind, amplitude)
    result = inpaint_mesh(damaged, roi, params, reference=mesh)
    assert result.info["converged"]
    return result.info["ratio"]


# ---- acceptance 1: the ROI Hausdorff distance to the undamaged mesh drops >= 5x ----------------
@pytest.mark.parametrize("kind,amplitude", [("noise", 0.5), ("crush", 0.3)])
def test_repair_sphere(sphere, kind, amplitude):
    assert _ratio(sphere, 0, kind, amplitude) >= 5  # measured 13.4 (noise), 11.6 (crush)
    assert _ratio(sphere, 0, kind, amplitude, initial="damaged") >= 5  # M = M_1 (thesis): 9.5, 49


@pytest.mark.data
@pytest.mark.parametrize("kind,amplitude", [("noise", 0.5), ("crush", 0.3)])
def test_repair_fandisk(fandisk, kind, amplitude):
    # a curved, crease-free site; across a crease (vertex 100) the diffused NCC round it off (2.6x,
    # 2.8x; 0.5x with M = M_1)
    assert _ratio(fandisk, 4708, kind, amplitude) >= 5  # measured 20.4, 26.5 (M = M_1: 7.2, 7.8)


@pytest.mark.data
@pytest.mark.parametrize("kind,amplitude", [("noise", 0.5), ("crush", 0.3)])
def test_repair_bunny(bunny, kind, amplitude):
    assert _ratio(bunny, 11980, kind, amplitude) >= 5  # measured 7.9, 11.0 (M = M_1: 4.6, 9.1)


def test_fill_hole_improves_coarse_patch(sphere):
    cut = cut_hole(sphere, 0, 0.3)
    result = inpaint_mesh(cut.meshes, "holes")
    radial = [(m.verts_packed()[result.roi].norm(dim=1) - 1).abs().max() for m in (result.source, result.mesh)]
    assert result.roi.sum() > cut.meshes.topology.boundary_loops[0].numel()  # patch + rim
    assert radial[1] < 0.5 * radial[0]  # measured 0.053 -> 0.019 (harmonic patch)


# ---- acceptance 2: the sub-mesh solve is the Dirichlet problem of the whole mesh --------------
def test_submesh_equals_whole_mesh_dirichlet(sphere):
    damaged, roi = damage_patch(sphere, 0, 4, "noise", 0.5)
    result = inpaint_mesh(damaged, roi, InpaintParams(submesh_rings=3, tol=1e-12))
    free = result.submesh
    ncc = normal_controlled_coordinates(result.initial)
    u_ref = ncc.delta - result.offset
    g = mesh_graph(damaged)
    u = graph_steady_state(g, u_ref, inpaint_drift(u_ref, g.edges, roi), fixed=~free)
    assert torch.equal(result.initial.verts_packed()[~roi], damaged.verts_packed()[~roi])  # only the ROI is faired
    assert torch.allclose(result.delta_star, u + result.offset, rtol=0, atol=1e-9 * u.abs().max())
    region = dilate(damaged, roi, 3)
    assert torch.equal(free, region & ~outer_rim(damaged, region))
    # the reconstruction solves N_FF V_F = delta*_F - N_FB V_B exactly
    residual = (torch.sparse.mm(ncc.operator, result.mesh.verts_packed()) - result.delta_star)[free]
    assert residual.abs().max() < 1e-10


def test_outside_submesh_bit_identical(sphere):
    damaged, roi = damage_patch(sphere, 0, 4, "crush", 0.3)
    for rings in (1, 3):
        result = inpaint_mesh(damaged, roi, {"submesh_rings": rings})
        outside = ring_distance(damaged, roi) > rings - 1  # the vertices not solved for
        assert torch.equal(~result.submesh, outside)
        assert torch.equal(result.mesh.verts_packed()[outside], damaged.verts_packed()[outside])
        assert not torch.equal(result.mesh.verts_packed()[roi], damaged.verts_packed()[roi])


def test_whole_mesh_conserves_mass_and_reports_bias(sphere):
    damaged, roi = damage_patch(sphere, 0, 4, "noise", 0.5)
    result = inpaint_mesh(damaged, roi, {"submesh_rings": None})
    info = result.info
    assert np.allclose(info["mass"], info["mass0"], rtol=1e-10)
    u, u_ref = result.delta_star - result.offset, result.delta - result.offset
    c = (u[~roi] / u_ref[~roi]).median(0).values
    assert np.allclose(info["c"], c.tolist()) and abs(c - 1).max() < 1e-2
    anchor = result.submesh.logical_not()
    assert anchor.sum() == 1 and ring_distance(damaged, roi)[anchor] == ring_distance(damaged, roi).max()
    assert torch.equal(result.mesh.verts_packed()[anchor], damaged.verts_packed()[anchor])


# ---- acceptance 3: identity, building blocks, errors ------------------------------------------
def test_empty_roi_is_identity(sphere):
    result = inpaint_mesh(sphere, torch.zeros(sphere.verts_packed().shape[0], dtype=torch.bool), reference=sphere)
    assert torch.equal(result.mesh.verts_packed(), sphere.verts_packed())
    assert result.info["iterations"] == 0 and result.info["hausdorff_after"] == 0.0


def test_offset_and_drift(sphere):
    delta = normal_controlled_coordinates(sphere).delta
    m = ncc_offset(delta, 1e-3)
    span = delta.max(0).values - delta.min(0).values
    assert torch.allclose((delta - m).min(0).values, 1e-3 * span)
    g = mesh_graph(sphere)
    roi = dilate(sphere, torch.arange(sphere.verts_packed().shape[0]) == 0, 2)
    u = delta - m
    theta = inpaint_drift(u, g.edges, roi)
    touch = roi[g.edges].any(1)
    p, q = g.edges[:, 0], g.edges[:, 1]
    assert torch.all(theta[:, touch] == 0)
    assert torch.allclose(theta[:, ~touch], ((u[q] - u[p]) / (u[q] + u[p])).T[:, ~touch])


def test_roi_hausdorff_closed_form():
    v, f = grid(9, 9)
    flat = Meshes(v, f)
    bumped = v.clone()
    bumped[40, 2] = 0.3  # the centre vertex: its distance to the flat star is the maximum
    roi = torch.zeros(81, dtype=torch.bool)
    roi[40] = True
    assert roi_hausdorff(flat.with_verts(bumped), flat, roi, samples=500) == pytest.approx(0.3, abs=1e-12)
    assert roi_hausdorff(flat, flat, roi) == 0.0


def test_bad_inputs(sphere):
    n = sphere.verts_packed().shape[0]
    with pytest.raises(InputError, match="covers all"):
        inpaint_mesh(sphere, torch.ones(n, dtype=torch.bool))
    with pytest.raises(InputError, match="one entry per vertex"):
        inpaint_mesh(sphere, torch.zeros(n - 1, dtype=torch.bool))
    with pytest.raises(InputError, match=r"\[0, "):
        inpaint_mesh(sphere, torch.tensor([n]))
    with pytest.raises(InputError, match="holes"):
        inpaint_mesh(sphere, "holes")  # closed: nothing to fill
    with pytest.raises(InputError, match="batch"):
        inpaint_mesh(Meshes([sphere.verts_packed()] * 2, [sphere.faces_packed()] * 2), torch.tensor([0]))
    d = ring_distance(sphere, torch.arange(n) == 0)
    with pytest.raises(MeshError, match="disk") as e:
        inpaint_mesh(sphere, (d >= 3) & (d <= 4))  # an annulus
    assert e.value.problem == "roi_not_disk"
    far = int(d.argmax())
    with pytest.raises(MeshError) as e:
        inpaint_mesh(sphere, torch.tensor([0, far]))  # two parts
    assert e.value.problem == "roi_not_disk"
    sheet = Meshes(*grid(8, 8))
    with pytest.raises(MeshError) as e:
        inpaint_mesh(sheet, torch.tensor([0, 1, 9]))  # a corner of the open sheet
    assert e.value.problem == "roi_on_border"
    with pytest.raises(InputError, match="submesh_rings"):
        InpaintParams(submesh_rings=0)
    with pytest.raises(InputError, match="unknown"):
        load_inpaint_params({"rings": 2})
    with pytest.raises(InputError, match="lies in the ROI"):
        inpaint_mesh(sphere, torch.tensor([0]), {"submesh_rings": None, "anchor": 0})


def test_config_file_is_the_defaults():
    from pathlib import Path

    assert load_inpaint_params(Path(__file__).parents[1] / "configs" / "inpaint.yaml") == InpaintParams()


def test_cli(tmp_path, sphere, capsys):
    damaged, roi = damage_patch(sphere, 0, 3, "crush", 0.3)
    src, ref = tmp_path / "damaged.obj", tmp_path / "sphere.obj"
    damaged.save(src)
    sphere.save(ref)
    ids = tmp_path / "roi.txt"
    np.savetxt(ids, torch.nonzero(roi).reshape(-1).numpy(), fmt="%d")
    out, report = tmp_path / "out.obj", tmp_path / "r.json"
    assert main(["inpaint", str(src), str(ids), str(out), "--reference", str(ref), "--report", str(report),
                 "--set", "submesh_rings=2", "--quiet"]) == 0
    r = json.loads(report.read_text())
    assert r["roi_vertices"] == int(roi.sum()) and r["ratio"] > 5 and r["params"]["submesh_rings"] == 2
    assert Meshes.load(out).verts_packed().shape == sphere.verts_packed().shape
    np.save(tmp_path / "mask.npy", roi.numpy())
    assert main(["inpaint", str(src), str(tmp_path / "mask.npy"), str(out), "--quiet"]) == 2  # exists
    assert "exists" in capsys.readouterr().err
    bad = tmp_path / "bad.txt"
    bad.write_text(f"{sphere.verts_packed().shape[0]}\n")
    assert main(["inpaint", str(src), str(bad), str(tmp_path / "o.obj"), "--quiet"]) == 2
    assert "[0, " in capsys.readouterr().err
