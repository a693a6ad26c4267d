# p-spectral mesh segmentation (thesis ch. 4, §4.4.3): the "segment" preset.
# Use: torchsurf segment MESH OUT --k K --p P --config configs/segment.yaml
# Every SpectralParams field may appear (see torchsurf/spectral/params.py).
method: admm      # M-ADMM (Algorithm 4); pgd: M-PGD (Algorithm 2)
p: 1.2            # small p: nearly piecewise-constant eigenfunctions on the parts
k: 2              # segments; the embedding is f^(2..k) unless n_eigs is set
weights: uniform  # mesh graph weights: uniform, cotan (clamped >= 0), scale_umbrella, kernel
tol: 1.0e-6       # stop rule per eigenvector (relative change and primal residual)
max_iter: 2000
beta: 5.0         # M-ADMM penalty (thesis)
seed: 0           # Gaussian starts
