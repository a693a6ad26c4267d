# Context-aware completion with a template patch; M_V = 0 on the seam strip.
# Preset 'complete' of torchsurf.restoration (the same values); units: the mesh is scaled to
# a unit mean edge length first. Use: torchsurf denoise IN OUT --config configs/complete.yaml
# Every other RestorationParams field may be added here (see its docstring).
lam: 1.0
a: 5.0
eps: 1.2
beta2: 30.0
max_iter: 100
