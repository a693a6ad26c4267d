# Hole filling: M_V = 0 on the patch, M_E = 0 around it; the rest is denoised.
# Preset 'fill-holes' of torchsurf.restoration (the same values); units: the mesh is scaled to
# a unit mean edge length first. Use: torchsurf denoise IN OUT --config configs/fill-holes.yaml
# Every other RestorationParams field may be added here (see its docstring).
lam: 1.0
a: 5.0
eps: 1.2
beta2: 30.0
max_iter: 100
