"""Mesh inpainting by NCC osmosis (thesis Algorithm 6): the sub-mesh solve (spec §2.5) against the
whole-mesh one (Neumann osmosis, one anchor per component, §2.4), measured in the same run.

For each mesh (an icosphere made in code; fandisk and the Stanford bunny from the shared data when
present) and each damage (normal noise of 0.5 mean edge lengths, or a crushed patch, on the
5-ring patch of a fixed vertex, ROI = patch + rim): seconds of :func:`inpaint_mesh` (best of
``--repeat``) for the whole mesh (Neumann, the thesis's Algorithm 6), for the sub-mesh's Dirichlet
problem solved on the whole mesh (``whole-D1``: ``restrict: false``, the same result as ``r_S = 1``)
for ``r_S = 1`` (default) and 3, and for ``r_S = 1`` with ``M = M_1`` (``initial: damaged``, the
thesis: the NCC operator of the damaged ROI instead of its bi-Laplacian fairing), the ratio whole / sub-mesh,
the ROI Hausdorff distance to the undamaged mesh before and after (and its drop), the mass bias
``c`` of the whole-mesh steady state (pitfall 2), and the agreement of each sub-mesh result with
the whole-mesh one: ``max |V_sub - V_whole|`` over the ROI in mean edge lengths.
Usage: ``python scripts/bench_inpaint.py [--quick] [--threads 1] [--repeat 3]``.
"""

from __future__ import annotations

from benchkit import data_dir, parse_args

from torchsurf import Meshes, icosphere
from torchsurf.meshosmosis import inpaint_mesh
from torchsurf.meshosmosis.inpaint_region import damage_patch

CASES = (("icosphere(5)", None, 0), ("fandisk", "fandisk.obj", 4708), ("bunny", "stanford-bunny.obj", 11980))
DAMAGES = (("noise", 0.5), ("crush", 0.3))


def timed(mesh, roi, reference, repeat, **params):
    """Best ``info["seconds"]`` of ``repeat`` runs (it stops before the Hausdorff metric) and the result."""
    results = [inpaint_mesh(mesh, roi, params, reference=reference) for _ in range(repeat)]
    return min(r.info["seconds"] for r in results), results[-1]


def main():
    args = parse_args(__doc__, repeat=(int, 3, "timing repeats (best of)"))
    repeat = 1 if args.quick else args.repeat
    for name, file, center in CASES[:1] if args.quick else CASES:
        if file is None:
            level = 3 if args.quick else 5
            mesh, name = Meshes(*icosphere(level)), f"icosphere({level})"
        elif (data_dir() / "meshes" / file).is_file():
            mesh = Meshes.load(data_dir() / "meshes" / file)
        else:
            print(f"{name}: {data_dir() / 'meshes' / file} is absent, skipped")
            continue
        v = mesh.verts_packed()
        e = mesh.topology.edges
        edge = float((v[e[:, 0]] - v[e[:, 1]]).norm(dim=1).mean())
        print(f"\n{name}: {v.shape[0]} vertices, damage site {center}, mean edge {edge:.4g}")
        print(f"  {'damage':6s} {'mode':8s} {'seconds':>8s} {'whole/sub':>9s} {'H before':>9s} {'H after':>9s} "
              f"{'drop':>6s} {'agree/edge':>10s}  c (whole)")
        for kind, amplitude in DAMAGES:
            damaged, roi = damage_patch(mesh, center, 5, kind, amplitude)
            t_whole, whole = timed(damaged, roi, mesh, repeat, submesh_rings=None)
            t_dir, full = timed(damaged, roi, mesh, repeat, submesh_rings=1, restrict=False)
            rows = [("whole", t_whole, whole), ("whole-D1", t_dir, full)]
            for rings in (1, 3):
                t, sub = timed(damaged, roi, mesh, repeat, submesh_rings=rings)
                rows.append((f"r_S={rings}", t, sub))
            t, thesis = timed(damaged, roi, mesh, repeat, initial="damaged")
            rows.append(("r_S=1 M1", t, thesis))
            same = float((rows[2][2].mesh.verts_packed() - full.mesh.verts_packed()).abs().max())
            print(f"  {kind:6s} r_S=1 on M_S against the same Dirichlet problem on the whole mesh: max |dV| {same:.1e}, "
                  f"{t_dir / rows[2][1]:.1f}x faster")
            for mode, t, r in rows:
                i = r.info
                agree = float((r.mesh.verts_packed() - whole.mesh.verts_packed())[roi].norm(dim=1).max()) / edge
                speed = f"{t_whole / t:9.1f}" if mode != "whole" else f"{'':9s}"
                c = ", ".join(f"{x:.5f}" for x in whole.info["c"]) if mode == "whole" else ""
                print(f"  {kind:6s} {mode:8s} {t:8.3f} {speed} {i['hausdorff_before']:9.3g} {i['hausdorff_after']:9.3g} "
                      f"{i['ratio']:6.2f} {agree if mode != 'whole' else 0.0:10.3g}  {c}")


if __name__ == "__main__":
    main()
