# Farmland worth registering to a map: flat, 1 km square, the red 2 m cloth at the origin in a
# field. Fields of seven crops with their rows and tramlines, a paved road with trees along it,
# dirt tracks, hedgerows, a farmstead and a pond, laid out from landscape.seed (sim/scene/landscape.py;
# docs/scenes.md). The car and the tarp of flat_field stay, for the segmentation to reject.
name: farmland
description: Flat 1 km of fields, roads, hedgerows, a farmstead and a pond; red 2 m cloth at the origin, a reddish car and tarp
terrain:
  kind: flat
  size_m: [1000.0, 1000.0]
  grid_n: 201
  texture: {kind: grass, seed: 1, patch_variation: 0.12, patch_scale_m: 40.0}
target:
  north_m: 0.0
  east_m: 0.0
  size_m: 2.0
  color_rgb: [0.85, 0.06, 0.05]
objects:
  - {kind: box, north_m: 38.0, east_m: -31.0, size_m: [4.2, 1.8, 1.5], yaw_deg: 30.0, color_rgb: [0.55, 0.13, 0.10]}
  - {kind: tarp, north_m: -62.0, east_m: 48.0, size_m: [3.0, 2.0, 0.1], yaw_deg: 15.0, color_rgb: [0.78, 0.36, 0.18]}
scatter:
  - {kind: tree, count: 8, seed: 3, size_m: [6.0, 6.0, 10.0], radius_m: 400.0, keep_clear_m: 40.0}
landscape:
  seed: 11
  season: 0.6
  fields: {size_m: [70.0, 200.0], orientation_deg: 12.0}
  roads: {paved: 1, track_fraction: 0.35}
  farmstead: {count: 1, distance_m: [110.0, 260.0]}
  ponds: {count: 1, radius_m: [10.0, 16.0], distance_m: [70.0, 240.0]}
