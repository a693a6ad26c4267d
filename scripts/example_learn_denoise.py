"""Learn the denoiser's fidelity weight ``lam`` by gradient descent through the unrolled ADMM.

A few noisy/clean pairs are made in code (CAD-like boxes of different proportions and
resolutions, Gaussian noise along the normals with different seeds and levels), split into a
training and a validation set. :class:`torchsurf.restoration.DenoiseLayer` runs ``--iters``
ADMM iterations with ``lam = exp(log_lam)``; Adam lowers the training loss, the mean over
faces of ``|N(V) - N_GT|²`` (= ``2 - 2 cos``, a smooth stand-in for the squared angle), and
every epoch prints the validation MSAE (:func:`torchsurf.restoration.msae`, rad²) with ``lam``.

The start is deliberately poor: ``lam = 30`` (100 times the preset's 0.3), a fidelity so strong
that the denoiser barely leaves the noisy input. The other parameters are the
``denoise-gaussian`` preset except ``eps = 2`` (``beta1 = 2a``): the firm threshold's middle
branch has slope ``eps / (eps - 1)``, 6 at the preset's 1.2, and through 20 unrolled
iterations that expansion makes the unrolled map so sensitive to ``lam`` that its local
gradient no longer follows the trend of the loss; at ``eps = 2`` (slope 2) it does.

When the shared Gaussian denoising pairs are present (``$TORCHSURF_DATA/denoising``, see
``benchkit.data_dir``), their MSAE at the starting and at the learned ``lam`` is printed too: a
check on real CAD meshes that took no part in the training.

Usage: ``python scripts/example_learn_denoise.py [--quick] [--threads N] [--epochs N]
[--iters N] [--lr X] [--lam0 X]``. ``--quick``: small meshes, a few epochs, no shared pairs
(a smoke run).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from torchsurf.ops import face_normals
from torchsurf.restoration import DenoiseLayer, add_noise, load_params, msae
from torchsurf.structures import Meshes, box

#: (grid cells per side, box size, noise level gamma, noise seed) of each pair.
TRAIN = [(6, (1.0, 1.0, 1.0), 0.3, 1), (6, (1.3, 1.0, 0.8), 0.25, 2), (5, (1.2, 1.0, 1.0), 0.35, 3)]
VALID = [(7, (1.0, 0.8, 1.2), 0.3, 11), (6, (1.1, 1.1, 0.9), 0.3, 12)]
QUICK_TRAIN = [(3, (1.0, 1.0, 1.0), 0.3, 1), (3, (1.3, 1.0, 0.8), 0.3, 2)]
QUICK_VALID = [(3, (1.0, 0.8, 1.2), 0.3, 11)]
PARAMS = load_params("denoise-gaussian", {"eps": 2.0})
#: Shared pairs with Gaussian noise (the impulsive one needs another preset).
SHARED = ("Fandisk0.3", "Block0.4")


@dataclass(frozen=True)
class Pairs:
    """Noisy inputs and their clean references, one packed batch each (same topology)."""

    noisy: Meshes
    clean: Meshes


def make_pairs(spec: list[tuple]) -> Pairs:
    """Boxes ``box(n, size)`` with noise ``gamma`` x mean edge length along the normals (seeded)."""
    shapes = [box(n, size) for n, size, _, _ in spec]
    clean = Meshes([v for v, _ in shapes], [f for _, f in shapes])
    noisy = [add_noise(clean[b], gamma, generator=torch.Generator().manual_seed(seed))
             for b, (_, _, gamma, seed) in enumerate(spec)]
    return Pairs(clean.with_verts(torch.cat(noisy)), clean)


def normal_loss(verts: torch.Tensor, pairs: Pairs) -> torch.Tensor:
    """() mean over meshes of the mean over faces of ``|N(verts) - N_GT|²``."""
    faces = pairs.clean.faces_packed()
    sq = (face_normals(verts, faces) - face_normals(pairs.clean.verts_packed(), faces)).pow(2).sum(1)
    per_mesh = sq.new_zeros(len(pairs.clean)).index_add_(0, pairs.clean.face_batch, sq)
    return (per_mesh / pairs.clean.num_faces_per_mesh().to(sq)).mean()


def validation_msae(layer: DenoiseLayer, pairs: Pairs) -> float:
    """Mean validation MSAE (rad²) of the layer's output."""
    with torch.no_grad():
        return float(msae(layer(pairs.noisy), pairs.clean.verts_packed(), pairs.clean).mean())


def shared_pairs(folder) -> dict[str, Pairs]:
    """The :data:`SHARED` pairs found under ``folder`` (``NAME/Noisy.obj``, ``NAME/Original.obj``)."""
    found = [folder / name for name in SHARED if (folder / name / "Noisy.obj").is_file()]
    return {d.name: Pairs(Meshes.load(d / "Noisy.obj"), Meshes.load(d / "Original.obj")) for d in found}


def train(train_pairs: Pairs, valid_pairs: Pairs, epochs: int, iters: int, lr: float, lam0: float,
          report=print) -> dict:
    """Adam on ``log(lam)``, one full-batch step per epoch; returns the per-epoch history
    ``{"lam", "loss", "valid_msae"}`` (entry 0: the start) and the seconds."""
    layer = DenoiseLayer(PARAMS, n_iter=iters, lam=lam0)
    opt = torch.optim.Adam(layer.parameters(), lr=lr)
    history = {"lam": [], "loss": [], "valid_msae": []}
    t0 = time.perf_counter()
    for epoch in range(epochs + 1):
        loss = normal_loss(layer(train_pairs.noisy), train_pairs)
        history["lam"].append(float(layer.lam.detach()))
        history["loss"].append(float(loss.detach()))
        history["valid_msae"].append(validation_msae(layer, valid_pairs))
        report(f"epoch {epoch:2d}  lam {history['lam'][-1]:8.4f}  train loss {history['loss'][-1]:.4f}  "
               f"valid MSAE {history['valid_msae'][-1]:.4f} rad²  ({time.perf_counter() - t0:.1f} s)")
        if epoch < epochs:  # the last pass only measures the final parameter
            opt.zero_grad()
            loss.backward()
            opt.step()
    history["seconds"] = time.perf_counter() - t0
    return history


def main():
    from benchkit import data_dir, parse_args

    args = parse_args(__doc__, epochs=(int, 15, "Adam steps (default 15; --quick: 3)"),
                      iters=(int, 20, "unrolled ADMM iterations (default 20; --quick: 6)"),
                      lr=(float, 0.4, "Adam learning rate on log(lam)"),
                      lam0=(float, 30.0, "starting lam (deliberately poor)"))
    t0, quick = time.perf_counter(), args.quick
    train_pairs = make_pairs(QUICK_TRAIN if quick else TRAIN)
    valid_pairs = make_pairs(QUICK_VALID if quick else VALID)
    epochs, iters = (3, 6) if quick else (args.epochs, args.iters)
    print(f"{len(train_pairs.clean)} training / {len(valid_pairs.clean)} validation pairs, "
          f"{int(train_pairs.clean.num_faces_per_mesh().sum())} / {int(valid_pairs.clean.num_faces_per_mesh().sum())} "
          f"faces; {iters} unrolled iterations; noisy valid MSAE "
          f"{float(msae(valid_pairs.noisy.verts_packed(), valid_pairs.clean.verts_packed(), valid_pairs.clean).mean()):.4f}")
    h = train(train_pairs, valid_pairs, epochs, iters, args.lr, args.lam0)
    start, end = h["valid_msae"][0], h["valid_msae"][-1]
    print(f"validation MSAE {start:.4f} -> {end:.4f} rad² ({100 * (1 - end / start):.1f}% lower), "
          f"lam {h['lam'][0]:.3g} -> {h['lam'][-1]:.3g}, training {h['seconds']:.1f} s wall, "
          f"{torch.get_num_threads()} thread(s)")
    for name, pairs in ({} if quick else shared_pairs(data_dir() / "denoising")).items():
        noisy = float(msae(pairs.noisy.verts_packed(), pairs.clean.verts_packed(), pairs.clean).mean())
        before, after = (validation_msae(DenoiseLayer(PARAMS, n_iter=iters, lam=lam), pairs)
                         for lam in (h["lam"][0], h["lam"][-1]))
        print(f"shared {name}: MSAE noisy {noisy:.4f}, lam {h['lam'][0]:.3g} {before:.4f}, learned lam "
              f"{h['lam'][-1]:.3g} {after:.4f} rad² ({100 * (1 - after / before):.1f}% lower)")
    print(f"total {time.perf_counter() - t0:.1f} s wall")


if __name__ == "__main__":
    main()
