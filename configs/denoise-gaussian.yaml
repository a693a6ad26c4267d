# Feature-aware denoising, Gaussian noise (sigma = gamma x mean edge length).
# Preset 'denoise-gaussian' of torchsurf.restoration (the same values); units: the mesh is scaled to
# a unit mean edge length first. Use: torchsurf denoise IN OUT --config configs/denoise-gaussian.yaml
# Every other RestorationParams field may be added here (see its docstring).
lam: 0.3
a: 1.5
eps: 1.2
beta2: 14.0
threshold: 20.0
max_iter: 100
