"""Thesis Fig. 3.7 (Example 3): GTT against displacement mapping (DM, thesis (1.47)) on a
parametric sphere, cylinder and torus.

Each base ``X(t, s)`` has a patch ``P`` that is a ``(t, s)`` rectangle on its grid lines; the
texture is ``3 x 3`` smooth bumps on a 150 x 150 grid, peak height 5 % of the patch side. The
ground truth lays the texture linearly over the rectangle and moves every texture vertex
along the exact surface normal by its (rescaled) height, ``X_T = X_I + N_I h``. GTT (thesis
defaults, r = 20 %, seed 0) starts the boundary bijection at the rectangle's ``(t0, s0)``
corner (``start_offset="nearest"``, the user-prescribed orientation), so both place the texture
the same way round. Each base is turned so that the patch's centre normal is ``+z``, the
texture's up (Ch. 3 has no rigid pre-alignment, so LAP, which keeps the texture's own
orientation, needs this; the thesis's LAP values, close to the others, suggest the same); an
extra row gives GTT-LAP on the bases as built (patch normal along ``+x``, spec P12). Prints d_H(M_GT, M_T) between the two textured patches (symmetric surface
Hausdorff: vertices + 10,000 area samples per side), in units of the unit sphere / cylinder,
beside the thesis's values (column order inferred from the caption, spec P15).
Usage: ``python scripts/reproduce_fig3_7.py [--quick] [--threads N]``.
"""

from __future__ import annotations

import math

import torch
from benchkit import parse_args

from torchsurf.restoration.metrics import hausdorff
from torchsurf.structures import Meshes
from torchsurf.texture import transfer
from torchsurf.texture.examples import egg_crate, parametric_surface

MODELS = ("lap", "ncc", "mve")
THESIS = {"lap": (4.05e-2, 1.73e-2, 1.71e-2), "ncc": (4.10e-2, 1.48e-2, 1.28e-2), "mve": (4.09e-2, 1.72e-2, 1.73e-2)}
#: (kind, grid n_t x n_s, t range, s range): patch sides about pi/2 (the torus: radii 1 and 0.4)
SURFACES = (("sphere", (64, 31), (-math.pi / 4, math.pi / 4), (-math.pi / 4, math.pi / 4)),
            ("cylinder", (64, 33), (-math.pi / 4, math.pi / 4), (-math.pi / 4, math.pi / 4)),
            ("torus", (96, 48), (-math.pi / 6, math.pi / 6), (-math.pi / 2, math.pi / 2)))


#: turns +x (the patch centres' normal) to +z (the texture's up)
TURN = torch.tensor([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], dtype=torch.float64)


def run(surface, texture, t_range, s_range, model: str, turned: bool = True) -> float:
    """d_H(M_GT, M_T) of one GTT run on ``surface`` (turned by :data:`TURN`, or as built)."""
    turn = TURN if turned else torch.eye(3, dtype=torch.float64)
    base = Meshes(surface.mesh.verts_packed() @ turn.T, surface.mesh.faces_packed())
    t0, s0 = (torch.tensor(x, dtype=torch.float64) for x in (t_range[0], s_range[0]))
    corner = surface.point(t0, s0) @ turn.T
    r = transfer(base, surface.patch_mask(t_range, s_range), texture, model=model, rate=20, seed=0,
                 start_offset="nearest", start_point=corner.tolist())
    gt = Meshes(surface.displacement_mapping(r.setup.texture, t_range, s_range) @ turn.T, r.setup.texture.faces,
                validate=False)
    d = float(hausdorff(gt, r.patch_mesh(), samples=10_000).max[0])
    rep = r.report()
    peak = float(r.setup.texture.displacement[:, 2].max())
    print(f"  {surface.kind:8s} {model}{'' if turned else ' (not turned)'}: d_H {d:.3e} (peak height "
          f"{peak:.3f}), {rep['constraints']} constraints, {rep['iterations']} it, {rep['seconds']['total']:.1f} s",
          flush=True)
    return d


def main() -> None:
    args = parse_args(__doc__)
    texture = egg_crate(50 if args.quick else 150, bumps=3, height=0.05)
    table = {m: [] for m in (*MODELS, "lap unturned")}
    for kind, (n_t, n_s), t_range, s_range in SURFACES:
        surface = parametric_surface(kind, n_t, n_s)
        for model in MODELS:
            table[model].append(run(surface, texture, t_range, s_range, model))
        table["lap unturned"].append(run(surface, texture, t_range, s_range, "lap", turned=False))
    print(f"\nFig. 3.7, d_H(M_GT, M_T) against displacement mapping (here | thesis), "
          f"{texture.grid_shape[0]}x{texture.grid_shape[1]} texture")
    print(f"{'model':16s}" + "".join(f" | {kind:>19s}" for kind, *_ in SURFACES))
    for model in MODELS:
        print(f"{'GTT-' + model.upper():16s}" + "".join(f" | {d:9.2e} {t:9.2e}"
                                                       for d, t in zip(table[model], THESIS[model])))
    print(f"{'GTT-LAP unturned':16s}" + "".join(f" | {d:9.2e} {'':9s}" for d in table["lap unturned"]))
    best = [min(MODELS, key=lambda m: table[m][k]).upper() for k in range(len(SURFACES))]
    print("lowest d_H per surface: " + ", ".join(f"{kind} {b}" for (kind, *_), b in zip(SURFACES, best))
          + " (thesis: NCC on the cylinder and the torus)")


if __name__ == "__main__":
    main()
