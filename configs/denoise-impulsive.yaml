# Feature-aware denoising, impulsive noise (some vertices displaced far).
# Preset 'denoise-impulsive' of torchsurf.restoration (the same values); units: the mesh is scaled to
# a unit mean edge length first. Use: torchsurf denoise IN OUT --config configs/denoise-impulsive.yaml
# The constants shared by both denoising presets were chosen by leave-one-out
# (scripts/reproduce_fig2_7.py --leave-one-out); every other RestorationParams field may be
# added here (see its docstring).
lam: 0.3
a: 0.5
eps: 1.1
beta2: 12.0
threshold: 15.0
max_iter: 100
tol: 0.0001
stop_rule: energy
feature_guidance: true
guidance_ratio: 1.0
guidance_rings: 2
smooth_weight: 3.0
safeguard: true
