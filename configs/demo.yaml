# torchsurf demo (the built-in default job): `torchsurf demo --config configs/demo.yaml`.
# These are the defaults; edit a copy to change the mesh, the noise or the solver.
mesh:
  n: 12                   # box with an n x n grid of squares on every side
  size: [2.0, 1.5, 1.0]
noise:
  gamma: 0.3              # sigma = gamma x mean edge length
  direction: normal       # or: random
  seed: 0
denoise:
  preset: denoise-gaussian   # see configs/denoise-gaussian.yaml
  overrides: {}              # e.g. {lam: 0.5, max_iter: 50}
