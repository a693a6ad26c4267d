# Geometric texture transfer (thesis ch. 3, Algorithm 1): the defaults of spec §6.4.
# Use: torchsurf transfer BASE REGION TEXTURE OUT --model mve --config configs/transfer.yaml
# Top-level values apply to every model; a model's section (lap / ncc / mve) overrides them
# when that model runs. Every TransferParams field may appear (see its docstring).
model: ncc
rate: 20                    # percent of P's interior vertices drawn as soft constraints
penalty_convention: thesis  # mu = lambda^2 (LAP, NCC), mu = 2 lambda (MVE); "mu": mu = lam
seed: 0                     # constraint draw and random boundary offset
start_offset: random        # b_S[0] -> refined b_P[offset]: an int, random, or nearest (+ start_point)
refine: length              # inserted b_P points per edge: length (proportional) or equal_per_edge
param_weights: mean_value   # Tutte weights of both disk maps (mean_value is always bijective)
amplitude: 1.0              # image / .npy textures: height of a white pixel, in pixel spacings
lap:
  lam: 10.0                 # mu = 100
  lap_weights: cotan
  boundary_rows: drop
ncc:
  lam: 10.0                 # mu = 100
  tol: 1.0e-4               # stop rule (3.28)
  max_iter: 50
mve:
  lam: 1.0                  # mu = 2
  tol: 1.0e-4
  max_iter: 100
  jacobian: frozen_normal   # thesis (3.23); exact or block_diagonal
  gn_solver: pcg            # CG preconditioned by one mean-value factorization; direct: thesis
  armijo_c: 1.0e-4
  init: texture             # V^(0) = V_S (boundary on b_P); or ncc
