# osmosis preset 'shadow' (= torchsurf.osmosis.params.PRESETS['shadow']); keys: see OsmosisParams
model: nonlinear
tau: 1000.0
T: 10000.0
eps: 1.0e-07
offset: 0.01
