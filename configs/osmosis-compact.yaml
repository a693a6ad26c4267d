# osmosis preset 'compact' (= torchsurf.osmosis.params.PRESETS['compact']); keys: see OsmosisParams
model: nonlinear
tau: 10.0
T: 140.0
eps: 0.0001
offset: 1.0
thickening: 2
