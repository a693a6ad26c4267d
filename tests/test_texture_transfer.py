"""End-to-end GTT (thesis Algorithm 1) with the three descriptor models (spec §8, §10)."""

import math

import pytest
import torch
from test_texture import bump, plane_case, sphere_cap

from torchsurf.errors import InputError, MeshError
from torchsurf.restoration.metrics import hausdorff
from torchsurf.structures import Meshes
from torchsurf.texture import MODELS, height_field_texture, transfer


def translated_texture(result) -> torch.Tensor:
    """The scaled texture moved rigidly onto its seam: the exact transfer on a plane."""
    s = result.setup
    b0 = s.texture.loop[0]
    return s.texture.verts + (s.fixed_positions[b0] - s.texture.verts[b0])


@pytest.mark.parametrize("model", MODELS)
def test_flat_plane_reproduces_plane_and_heights(model, device):
    base, mask, tex = plane_case()
    base = base.to(device)  # set-up on the host, encode and decode on the base's device
    r = transfer(base, mask, tex, model=model, rate=100, start_offset=0, **({} if model == "lap" else {"tol": 1e-12}))
    assert r.texture_verts.device == r.mesh.device == base.device
    exact = translated_texture(r).to(device)
    assert (r.texture_verts - exact).abs().max() < 1e-8
    assert math.isclose(float(r.texture_verts[:, 2].max()), 0.75, rel_tol=1e-8)  # amplitude 3, scale 1/4
    out = r.mesh  # validated on construction: manifold, oriented
    kept = r.setup.assembly.base_vertex >= 0
    assert torch.equal(out.verts_packed()[kept], base.verts_packed()[r.setup.assembly.base_vertex[kept]])


def test_tilted_scaled_patch_fig3_4_analog():
    """A similarity of the base: MVE (and NCC with its normal update) still give the similar
    image of the flat transfer; LAP and a single NCC solve keep the texture's own orientation."""
    base, mask, tex = plane_case()
    c, s = math.cos(1.0), math.sin(1.0)
    R = 1.7 * torch.tensor([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=torch.float64)
    tilted = Meshes(base.verts_packed() @ R.T, base.faces_packed())
    gt = translated_texture(transfer(base, mask, tex, model="lap", rate=20, start_offset=0)) @ R.T
    height = 0.75 * 1.7
    err = {}
    for name, model, kw in (("lap", "lap", {}), ("ncc1", "ncc", {"max_iter": 1}), ("ncc", "ncc", {}),
                            ("mve", "mve", {})):
        r = transfer(tilted, mask, tex, model=model, rate=20, start_offset=0, **kw)
        err[name] = float((r.texture_verts - gt).norm(dim=1).max()) / height
    assert err["lap"] > 0.05 and err["ncc1"] > 0.05, err  # measured 0.13, 0.20
    assert err["ncc"] < 1e-4 and err["mve"] < 1e-4, err  # measured 1.4e-6, 3.2e-6


def test_flat_texture_mve_equals_ncc_and_error_falls_with_rate():
    """Example 1 analysis: with a flat source MVE is the NCC linear problem (equal mu), and
    d_H(M_I, M_T) decreases as more constraints are drawn."""
    base, mask = sphere_cap(3)
    tex = height_field_texture(torch.zeros(30, 30))
    d_h = {}
    for rate in (5, 80):
        ncc = transfer(base, mask, tex, model="ncc", rate=rate, lam=10.0, penalty_convention="mu")
        mve = transfer(base, mask, tex, model="mve", rate=rate, lam=10.0, penalty_convention="mu")
        assert ncc.report()["mu"] == mve.report()["mu"] == 10.0
        assert (ncc.texture_verts - mve.texture_verts).abs().max() < 1e-8
        d_h[rate] = float(hausdorff(base, ncc.mesh, samples=2000).max[0])
    assert d_h[80] < 0.7 * d_h[5], d_h


def test_models_on_a_sphere_report_lambda_mu_and_history():
    base, mask = sphere_cap(3)
    tex = height_field_texture(bump(32), amplitude=2.0)
    expected = {"lap": (10.0, 100.0), "ncc": (10.0, 100.0), "mve": (1.0, 2.0)}
    for model in MODELS:
        r = transfer(base, mask, tex, model=model, seed=1)
        rep = r.report()
        assert (rep["lam"], rep["mu"]) == expected[model]
        assert rep["constraints"] > 0 and rep["output_faces"] == r.mesh.faces_packed().shape[0]
        assert set(rep["seconds"]) >= {"region", "boundary", "parametrize", "constraints", "encode", "solve",
                                       "assemble", "total"}
        assert int(r.mesh.topology.n_components) == 1 and not r.mesh.reports[0].problems
        # the texture lies outside the sphere by about its (scaled) heights
        lift = r.texture_verts.norm(dim=1) - 1.0
        assert 0.5 * float(lift.max()) < 2.0 * r.setup.scale < 2.0 * float(lift.max())
        if model == "lap":
            assert r.history is None and rep["iterations"] == 0
        else:
            assert 1 <= rep["iterations"] <= 15 and len(rep["energy"]) == rep["iterations"] + 1
        if model == "mve":
            e = torch.tensor(rep["energy"])
            assert bool((e[1:] <= e[:-1] * (1 + 1e-12)).all())  # Armijo: never increases


def test_mve_from_the_ncc_solution():
    """init="ncc" starts far lower (the MVE and NCC weights are alike) and reaches the same
    minimum as the thesis start V^(0) = V_S."""
    base, mask = sphere_cap(3)
    tex = height_field_texture(bump(24), amplitude=2.0)
    a = transfer(base, mask, tex, model="mve").report()
    b = transfer(base, mask, tex, model="mve", init="ncc")
    eb = b.report()["energy"]
    assert eb[0] < 1e-2 * a["energy"][0] and b.report()["iterations"] <= a["iterations"]
    assert math.isclose(eb[-1], a["energy"][-1], rel_tol=1e-5)  # measured 6e-7 apart


def test_transfer_bad_inputs():
    base, mask = sphere_cap(3)
    with pytest.raises(MeshError) as e:
        transfer(base, mask, height_field_texture(torch.zeros(4, 4)))
    assert e.value.problem == "boundary_count_mismatch"
    with pytest.raises(InputError, match="unknown transfer parameters"):
        transfer(base, mask, height_field_texture(bump(24)), jacobain="exact")
    with pytest.raises(InputError, match="model must be one of"):
        transfer(base, mask, height_field_texture(bump(24)), model="dm")
    with pytest.raises(InputError, match="bool mask"):
        transfer(base, mask.long(), height_field_texture(bump(24)))


def test_displacement_mapping_analog_fig3_7():
    """Example 3 in small: on a parametric cylinder GTT-NCC / MVE land within an order of
    magnitude of the thesis's 1e-2 range of DM; LAP only when the patch faces the texture's up."""
    from torchsurf.texture.examples import egg_crate, parametric_surface

    surface = parametric_surface("cylinder", 64, 33)
    t_range = s_range = (-math.pi / 4, math.pi / 4)
    corner = surface.point(torch.tensor(t_range[0], dtype=torch.float64), torch.tensor(s_range[0], dtype=torch.float64))
    tex = egg_crate(40, bumps=3, height=0.05)
    d_h = {}
    for name, model, turn in (("ncc", "ncc", True), ("mve", "mve", True), ("lap", "lap", True),
                              ("lap unturned", "lap", False)):
        R = torch.tensor([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]], dtype=torch.float64) if turn else torch.eye(3).double()
        base = Meshes(surface.mesh.verts_packed() @ R.T, surface.mesh.faces_packed())
        r = transfer(base, surface.patch_mask(t_range, s_range), tex, model=model, start_offset="nearest",
                     start_point=(corner @ R.T).tolist())
        gt = Meshes(surface.displacement_mapping(r.setup.texture, t_range, s_range) @ R.T, tex.faces, validate=False)
        d_h[name] = float(hausdorff(gt, r.patch_mesh(), samples=2000).max[0])
    assert all(1e-3 < d_h[m] < 1e-1 for m in ("ncc", "mve", "lap")), d_h  # measured 1.7e-2 .. 2.3e-2
    assert d_h["lap unturned"] > 2 * d_h["ncc"], d_h  # measured 8.6e-2


def test_inputs_are_not_modified():
    base, mask = sphere_cap(3)
    tex = height_field_texture(bump(24), amplitude=2.0)
    before = (base.verts_packed().clone(), base.faces_packed().clone(), mask.clone(), tex.verts.clone())
    transfer(base, mask, tex, model="mve")
    after = (base.verts_packed(), base.faces_packed(), mask, tex.verts)
    assert all(torch.equal(a, b) for a, b in zip(before, after))
