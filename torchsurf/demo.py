"""The built-in default job (``torchsurf demo``): operators, curvature and batched implicit
fairing on meshes generated in code, with a JSON report, renders and a convergence plot."""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from .atomic import atomic_path, check_output_path
from .errors import InputError
from .linalg import add_diagonal, solve
from .loop import Scheme, run
from .ops import angle_defect, gaussian_curvature, mean_curvature, stiffness_and_mass, vertex_normals
from .ops.geometry import mean_edge_length
from .plot import plot_convergence, render_mesh
from .structures import Meshes, icosphere, torus


class ImplicitFairing(Scheme):
    """Semi-implicit mean-curvature flow ``(M^k + tau C^k) V^{k+1} = M^k V^k`` on a packed batch,
    each mesh rescaled after every step to its initial area and centroid, so that the flow
    removes noise without shrinking and converges per mesh (spec §6.2, S.I. scheme).

    ``tau`` is relative to each mesh's squared mean edge length, making it scale-free.
    """

    main_key = "verts"

    def __init__(self, meshes: Meshes, tau: float = 1.0):
        self.meshes = meshes
        self.n_items = len(meshes)
        self.owner = meshes.vertex_batch
        h = mean_edge_length(meshes.verts_packed(), meshes.topology, meshes.edge_batch, len(meshes))
        self.tau = tau * h[self.owner] ** 2  # (V,) per-vertex step, constant per mesh

    def item_index(self):
        return {"verts": self.owner}

    def _area_centroid(self, verts):
        c, a = stiffness_and_mass(self.meshes.with_verts(verts))
        area = a.new_zeros(self.n_items).index_add(0, self.owner, a)
        centroid = verts.new_zeros(self.n_items, 3).index_add(0, self.owner, a[:, None] * verts)
        return c, a, area, centroid / area[:, None]

    def init(self):
        verts = self.meshes.verts_packed().detach()
        _, _, self.area0, self.centroid0 = self._area_centroid(verts)
        return {"verts": verts}

    def step(self, state, active):
        v = state["verts"]
        c, a, _, _ = self._area_centroid(v)
        # (M + tau C): one block-diagonal SPD system for the whole batch, tau per mesh.
        new = solve(add_diagonal(c, a, self.tau), a[:, None] * v)
        _, _, area, centroid = self._area_centroid(new)
        scale = torch.sqrt(self.area0 / area)
        return {"verts": (new - centroid[self.owner]) * scale[self.owner, None] + self.centroid0[self.owner]}

    def energies(self, state):
        """Mean-curvature (bending) energy ``sum_i |(C V)_i|^2 / (2 A_i)`` per mesh, the discrete
        ``int 2 H^2 dA``: ``8 pi`` for any round sphere."""
        v = state["verts"]
        c, a, _, _ = self._area_centroid(v)
        cv = torch.sparse.mm(c, v)
        return v.new_zeros(self.n_items).index_add(0, self.owner, (cv * cv).sum(1) / (2 * a))


#: The built-in default job; ``configs/demo.toml`` holds the same values for editing.
DEFAULT_CONFIG = {
    "fairing": {
        "subdivisions": [3, 4, 4],  # icosphere level of each mesh of the batch
        "noise": [0.2, 0.2, 0.5],  # normal noise per mesh, in mean edge lengths
        "seed": 0,
        "tau": 0.5,  # time step, relative to the squared mean edge length
        "tol": 1e-4,
        "max_iter": 60,
    },
}


def load_config(path: str | Path | None) -> dict:
    """:data:`DEFAULT_CONFIG` updated from a TOML file; unknown or mistyped keys are errors."""
    config = {section: dict(values) for section, values in DEFAULT_CONFIG.items()}
    if path is None:
        return config
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read config ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: invalid TOML ({exc})") from None
    for section, values in data.items():
        if section not in config or not isinstance(values, dict):
            raise InputError(f"{p}: unknown section [{section}]; expected one of {sorted(config)}")
        for key, value in values.items():
            if key not in config[section]:
                raise InputError(f"{p}: unknown key {section}.{key}; expected one of {sorted(config[section])}")
            default = config[section][key]
            if type(value) is not type(default) and not (isinstance(default, float) and type(value) is int):
                raise InputError(f"{p}: {section}.{key} must be {type(default).__name__}, got {value!r}")
            config[section][key] = value
    fair = config["fairing"]
    if len(fair["noise"]) != len(fair["subdivisions"]):
        raise InputError(f"{p}: fairing.noise and fairing.subdivisions must have the same length")
    return config


def _noisy(verts, faces, sigma: float, generator: torch.Generator) -> torch.Tensor:
    n = vertex_normals(verts, faces)
    h = mean_edge_length(verts, Meshes(verts, faces).topology)
    return verts + sigma * h * torch.randn(verts.shape[0], 1, generator=generator, dtype=verts.dtype) * n


def run_demo(out: str | Path = "torchsurf-demo", config: str | Path | None = None, overwrite: bool = False,
             quiet: bool = False) -> dict:
    """Run the demo and write ``report.json``, PNG figures and the faired meshes to ``out``.

    Args:
        config: optional TOML file overriding :data:`DEFAULT_CONFIG` (see ``configs/demo.toml``).
    """
    fair = load_config(config)["fairing"]
    out = Path(out)
    outputs = ["report.json", "convergence.png", "sphere_mean_curvature.png", "torus_gaussian_curvature.png",
               "noisy_sphere.png", "faired_sphere.png"] + [f"faired_{i}.obj" for i in range(len(fair["noise"]))]
    for name in outputs:  # refuse before computing, not half-way through writing
        check_output_path(out / name, overwrite)
    sphere, ring = icosphere(4, 1.0), torus(80, 32, 1.0, 0.35)
    clean = Meshes([sphere[0], ring[0]], [sphere[1], ring[1]])

    # 1. Curvature facts on the clean meshes.
    h, k, defect = mean_curvature(clean), gaussian_curvature(clean), angle_defect(clean)
    n_s = sphere[0].shape[0]
    chi = [2, 0]
    report = {
        "sphere_mean_curvature": {"expected": 1.0, "min": float(h[:n_s].min()), "max": float(h[:n_s].max())},
        "sphere_gaussian_curvature": {"expected": 1.0, "min": float(k[:n_s].min()), "max": float(k[:n_s].max())},
        "gauss_bonnet_error": [abs(float(defect[s].sum()) - 2 * math.pi * c)
                               for s, c in zip((slice(0, n_s), slice(n_s, None)), chi)],
    }

    # 2. Batched implicit fairing of noisy spheres; the items converge at different iterations.
    g = torch.Generator().manual_seed(fair["seed"])
    bases = [icosphere(level, 1.0) for level in fair["subdivisions"]]
    noisy = Meshes([_noisy(v, f, sigma, g) for (v, f), sigma in zip(bases, fair["noise"])], [f for _, f in bases])
    result = run(ImplicitFairing(noisy, tau=fair["tau"]), max_iter=fair["max_iter"], tol=fair["tol"],
                 progress=not quiet)
    faired = noisy.with_verts(result.state["verts"])

    def roundness(v):  # relative spread of the distance to the centroid (0 for a sphere)
        r = (v - v.mean(0)).norm(dim=1)
        return float(r.std() / r.mean())

    report["fairing"] = {
        "iterations": result.iterations.tolist(),
        "converged": result.converged.tolist(),
        "stop_reason": result.stop_reason,
        "radius_spread_before": [roundness(v) for v in noisy.verts_list()],
        "radius_spread_after": [roundness(v) for v in faired.verts_list()],
    }

    # 3. Outputs, written atomically.
    out.mkdir(parents=True, exist_ok=True)
    v = clean.verts_packed()
    render_mesh(v[:n_s], sphere[1], out / "sphere_mean_curvature.png", values=h[:n_s], overwrite=overwrite,
                colorbar_label="H", title="mean curvature (expected 1)")
    render_mesh(v[n_s:], ring[1], out / "torus_gaussian_curvature.png", values=k[n_s:], cmap="coolwarm",
                overwrite=overwrite, colorbar_label="K", title="Gaussian curvature")
    last = noisy.num_verts_per_mesh()[-1].item()
    for name, mesh in (("noisy", noisy), ("faired", faired)):
        hv = mean_curvature(mesh)
        render_mesh(mesh.verts_list()[-1], bases[-1][1], out / f"{name}_sphere.png", values=hv[-last:],
                    overwrite=overwrite, colorbar_label="H", title=f"{name} sphere (noise {fair['noise'][-1]} h)")
    labels = ", ".join(f"{f.shape[0]} faces {sigma}h" for (_, f), sigma in zip(bases, fair["noise"]))
    plot_convergence(result, out / "convergence.png", tol=fair["tol"], energy_log=True, overwrite=overwrite,
                     title=f"implicit fairing: {labels}")
    faired.save([out / f"faired_{i}.obj" for i in range(len(faired))], overwrite=overwrite)
    with atomic_path(out / "report.json", overwrite=overwrite) as tmp:
        tmp.write_text(json.dumps(report, indent=2))
    if not quiet:
        print(json.dumps(report, indent=2))
        print(f"outputs in {out.resolve()}")
    return report
