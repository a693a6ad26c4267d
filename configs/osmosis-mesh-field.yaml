# torchsurf osmosis mesh-field: graph osmosis of a vertex field (thesis 5.6); the built-in defaults.
weights: uniform   # symmetric and positive on any mesh (cotan may be negative, uniform 1/|N(i)| is asymmetric);
                   # nonlocal: the eps-rescaled Gaussian kernel graph (5.3)
eps_edges: 2.0     # non-local kernel scale, in mean edge lengths
support: 3.0       # non-local kernel support, in units of the scale
band: 1            # rings of the drift-free band around the shadow border
init: field        # u0 = f; "constant": the field's mean (the field is rebuilt from its drift)
offset: 0.01       # added to the field (colours may be 0), removed after
scheme: implicit
tau: 1000.0
tol: 1.0e-08       # relative change ||u^k+1 - u^k|| / ||u^k|| (7.14)
max_steps: 200
