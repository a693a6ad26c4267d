"""The noise-level estimate (from a noisy mesh alone), the feature gate and the safeguard of
the denoiser, on meshes made here with known noise."""

import json

import pytest
import torch

from torchsurf.errors import InputError
from torchsurf.ops.geometry import face_normals
from torchsurf.restoration import denoise, restore
from torchsurf.restoration.guidance import feature_gate
from torchsurf.restoration.noise import add_noise, estimate_noise_level
from torchsurf.restoration.params import load_params
from torchsurf.structures import Meshes, box, cylinder, icosphere, torus


def noisy(mesh: Meshes, gamma, seed, **kw) -> Meshes:
    return mesh.with_verts(add_noise(mesh, gamma, generator=torch.Generator().manual_seed(seed), **kw))


SHAPES = {"icosphere": lambda: Meshes(*icosphere(4)), "box": lambda: Meshes(*box(20)),
          "torus": lambda: Meshes(*torus(48, 24)), "cylinder": lambda: Meshes(*cylinder(48, 12, 6))}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_clean_meshes_read_almost_no_noise(shape):
    assert float(estimate_noise_level(SHAPES[shape]())[0]) < 0.05


@pytest.mark.parametrize("shape", ["icosphere", "box", "torus"])
@pytest.mark.parametrize("gamma", [0.1, 0.3, 0.5, 0.8])
def test_normal_noise_level_is_read_within_20_percent(shape, gamma):
    est = float(estimate_noise_level(noisy(SHAPES[shape](), gamma, seed=int(gamma * 100)))[0])
    assert est == pytest.approx(gamma, rel=0.2)


def test_estimate_is_scale_free_batched_and_leaves_the_input():
    a, b = noisy(SHAPES["icosphere"](), 0.4, 5), noisy(SHAPES["box"](), 0.2, 6)
    before = a.verts_packed().clone()
    alone = torch.cat([estimate_noise_level(a), estimate_noise_level(b)])
    batch = Meshes([a.verts_packed(), b.verts_packed()], [a.faces_packed(), b.faces_packed()])
    assert torch.allclose(estimate_noise_level(batch), alone, rtol=1e-12)
    scaled = a.with_verts(a.verts_packed() * 37.0 + 5.0)
    assert float(estimate_noise_level(scaled)[0]) == pytest.approx(float(alone[0]), rel=1e-9)
    assert torch.equal(a.verts_packed(), before)


def test_impulsive_outliers_do_not_inflate_the_estimate():
    clean = SHAPES["box"]()
    # a tenth of the vertices thrown 3 edge lengths (std) away: the displacements' std over all
    # vertices is about 0.95 edge lengths, the typical vertex is clean
    est = float(estimate_noise_level(noisy(clean, 3.0, 7, fraction=0.1))[0])
    assert est < 0.25


def test_feature_gate_keeps_a_box_s_creases_and_clears_a_noisy_sphere():
    b = Meshes(*box(10))
    topo = b.topology
    n, ef = face_normals(b.verts_packed(), b.faces_packed()), topo.edge_faces
    dihedral_90 = (n[ef[:, 0]] * n[ef[:, 1]]).sum(1).abs() < 0.5
    gate = feature_gate(noisy(b, 0.2, 3), torch.full((topo.n_edges,), 20.0, dtype=torch.float64))
    assert bool(gate[dihedral_90].all())
    s = noisy(SHAPES["icosphere"](), 0.3, 4)
    assert float(feature_gate(s, torch.full((s.topology.n_edges,), 20.0, dtype=torch.float64)).double().mean()) < 0.01


def test_safeguard_keeps_the_input_when_the_result_turns_inside_out():
    m = noisy(SHAPES["icosphere"](), 0.2, 8)
    v = m.verts_packed()
    # a fidelity target mirrored in z: each face's normal turns from (x, y, z) to (-x, -y, z)
    p = load_params("denoise-gaussian").replace(lam=50.0, max_iter=20)
    mirrored = v * torch.tensor([1.0, 1.0, -1.0], dtype=v.dtype)
    off = restore(m, p.replace(safeguard=False), target=mirrored)
    on = restore(m, p.replace(safeguard=True), target=mirrored)
    assert not bool(off.fell_back[0]) and float(off.folded[0].isnan().all())
    assert bool(on.fell_back[0]) and float(on.folded[0, 1]) > 0.5 > float(on.folded[0, 0])
    assert torch.equal(on.meshes.verts_packed(), v)
    assert not torch.allclose(off.meshes.verts_packed(), v)


def test_denoise_report_says_noise_level_parameters_and_convergence():
    m = noisy(SHAPES["icosphere"](), 0.3, 9)
    result = denoise(m, load_params("denoise-gaussian").replace(max_iter=5))
    rep = json.loads(json.dumps(result.report(), allow_nan=False))["meshes"][0]
    assert rep["converged"] is False and rep["iterations"] == 5
    assert rep["noise_level"] == pytest.approx(0.3, rel=0.2)
    assert rep["params"] == load_params("denoise-gaussian").replace(max_iter=5).__dict__
    assert set(rep["safeguard"]) == {"folded_input", "folded_result", "kept_input"}


def test_bad_arguments_get_one_line_input_errors():
    m = SHAPES["icosphere"]()
    with pytest.raises(InputError, match="smoothing_iterations"):
        estimate_noise_level(m, smoothing_iterations=0)
    with pytest.raises(InputError, match="fraction"):
        add_noise(m, 0.3, fraction=1.5)
    with pytest.raises(InputError, match="threshold_deg"):
        feature_gate(m, torch.ones(5))
    with pytest.raises(InputError, match="rings"):
        feature_gate(m, 20.0, rings=-1)
