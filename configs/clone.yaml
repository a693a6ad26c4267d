# Mesh cloning via osmosis (thesis ch. 7, Algorithm 5): the defaults of CloneParams.
# Use: torchsurf clone TARGET ROI PATCH OUT --config configs/clone.yaml --set boundary=neumann
n_ext: 2                 # Omega_Ext width in BFS rings of the mixed triangulation (>= 1)
n_tr: 3                  # Omega_Tr width (>= 1; 0 would join Ext to Int)
boundary: dirichlet      # dOmega fixed to u_ROI: watertight, seam gap 0; neumann: the thesis's no-flux
tau: 1000.0              # implicit step
scheme: implicit         # or explicit (tau must then be below 1 / max |a_ii|)
tol: 1.0e-8              # stop rule (7.14): relative change
max_steps: 200
weights: uniform         # graph weights on C_Omega: uniform, cotan (clamped >= 0), kernel (+ sigma)
param_weights: cotan     # S2 map onto [0,1]^2; falls back to mean_value if a triangle flips
offset: min              # (7.10): m = min - eps * range; auto: 0 on positive axes; none
eps: 1.0                 # offset margin in units of the data range (the spec's 1e-3 amplifies the patch, see docs)
align: true              # S1: boundary-length scale, frame rotation, centroid translation
center: mean             # S1 centre of mass: vertex mean, or area (area-weighted)
roi_pair: null           # [v1, v2] adjacent ROI boundary vertices (target ids); null: by `pairs`
patch_pair: null         # [v1, v2] on the patch boundary (patch ids)
pairs: direction         # default pairs: v1 furthest along `direction` (+ successor), or first (smallest id)
direction: null          # [x, y, z]; null: per patch the axis most orthogonal to its mean normal
merge_tol: 1.0e-12       # S3 barycentric tolerance (on an edge / on a vertex)
