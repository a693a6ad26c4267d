# osmosis preset 'shadow-linear' (= torchsurf.osmosis.params.PRESETS['shadow-linear']); keys: see OsmosisParams
model: linear
tau: 1000.0
T: 10000.0
offset: 0.01
