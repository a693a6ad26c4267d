# Mesh inpainting by osmosis on Normal-Controlled Coordinates (thesis ch. 7, Algorithm 6).
# Use: torchsurf inpaint MESH ROI OUT --config configs/inpaint.yaml [--set key=value]
# ROI: a text file of 0-based vertex ids (the damage with its rim), a .npy bool vertex mask,
# or the word "holes" (close every hole with a coarse patch and inpaint patch + rim).
# Every InpaintParams field may appear (see its docstring); these are the defaults.
scheme: implicit        # implicit (preferred) or explicit osmosis steps
tau: 1000.0             # time step; explicit needs tau < 1 / max |a_ii|
tol: 1.0e-8             # stop rule (7.14): relative change of u
max_steps: 200
eps: 1.0e-3             # offset (7.15): m = min - eps * range, per NCC channel
weights: uniform        # osmosis graph weights: uniform, cotan (clamped), scale_umbrella, kernel
submesh_rings: 1        # r_S rings of M_S around the ROI (Dirichlet on its border); null: whole mesh
restrict: true          # solve on M_S only; false: the same Dirichlet problem on the whole mesh (slower)
roi_rings: 0            # grow the ROI by this many rings first
anchor: null            # whole-mesh mode: anchor vertex (null: farthest from the ROI)
rescale: false          # whole-mesh mode: divide the steady state by the mass bias c
initial: faired          # repair mode: N_w from the bi-Laplacian fairing of the ROI (damaged: M = M_1, the thesis)
patch_fairing: harmonic # holes: fairing of the coarse patch (harmonic or bilaplacian)
keep_longest_open: false
samples: 2000           # surface samples of the ROI Hausdorff distance (with --reference)
