# Feature-aware denoising, impulsive noise (a few vertices displaced far).
# Preset 'denoise-impulsive' of torchsurf.restoration (the same values); units: the mesh is scaled to
# a unit mean edge length first. Use: torchsurf denoise IN OUT --config configs/denoise-impulsive.yaml
# Every other RestorationParams field may be added here (see its docstring).
lam: 0.3
a: 0.5
eps: 1.1
beta2: 12.0
threshold: 15.0
max_iter: 100
