# p-spectral mesh segmentation (thesis ch. 4, §4.4.3): the "segment" preset.
# Use: torchsurf segment MESH OUT --k K --p P --config configs/segment.yaml
# Every SpectralParams field may appear (see torchsurf/spectral/params.py).
method: admm             # M-ADMM (Algorithm 4); pgd: M-PGD (Algorithm 2)
p: 1.2                   # small p: nearly piecewise-constant eigenfunctions on the parts
k: 2                     # segments; the embedding is f^(2..k) unless n_eigs is set
weights: cotan           # mesh graph weights: cotan (clamped >= 0), uniform, scale_umbrella, kernel
init: continuation       # exact eigenpairs at p = 2 (scipy), then p lowered in steps (random starts stall at small p)
continuation_step: 0.2
continuation_iter: 200   # iterations per intermediate p
tol: 1.0e-6              # stop rule per eigenvector (relative change; M-ADMM also primal residual)
max_iter: 1000
beta: 5.0                # M-ADMM penalty (thesis)
alpha: 1.0               # M-PGD largest step, with Armijo backtracking and renormalisation
line_search: true
renormalize: true
seed: 0                  # Gaussian starts
