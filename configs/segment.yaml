# p-spectral mesh segmentation (thesis ch. 4, §4.4.3): the "segment" preset.
# Use: torchsurf segment MESH OUT --k K --p P --config configs/segment.yaml
# Every SpectralParams field may appear (see torchsurf/spectral/params.py).
method: admm             # M-ADMM (Algorithm 4); pgd: M-PGD (Algorithm 2)
p: 1.2                   # small p: nearly piecewise-constant eigenfunctions on the parts
k: 2                     # segments; the embedding is f^(2..k) unless n_eigs is set
weights: cotan           # mesh graph weights: cotan (clamped >= 0), uniform, scale_umbrella, kernel
init: continuation       # exact eigenpairs at p = 2 (scipy), then p lowered in steps (random starts stall at small p)
continuation_step: 0.4   # p = 2 -> 1.6 -> 1.2 (docs/plaplacian-speed.md: as right as steps of 0.2, half the iterations)
continuation_iter: 100   # iterations per intermediate p
tol: 1.0e-6              # stop rule per eigenvector (relative change; M-ADMM also primal residual)
max_iter: 200            # at the final p; the lobes' parts are settled long before the eigen-residual
beta: 5.0                # M-ADMM penalty (thesis), rescaled per graph by residual balancing
residual_balancing: true # beta = 5 suits the thesis's 225-vertex square, not 10^4-10^5-vertex meshes
relaxation: 1.6          # M-ADMM over-relaxation (Boyd et al. 2011, §3.4.3)
alpha: 1.0               # M-PGD largest step, with Armijo backtracking and renormalisation
line_search: true
renormalize: true
seed: 0                  # Gaussian starts
