# osmosis preset 'compact-linear' (= torchsurf.osmosis.params.PRESETS['compact-linear']); keys: see OsmosisParams
model: linear
tau: 100.0
T: 17000.0
offset: 1.0
thickening: 2
