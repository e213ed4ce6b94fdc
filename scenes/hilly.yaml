# Procedural hills (seeded): the target lies on a slope, so the flat-ground
# assumption of eq. 3.13 is broken. 257 x 257 vertices over 800 m (3.1 m cells).
# Farmland over the hills (landscape:, docs/scenes.md): fields, a road, tracks,
# hedgerows, a farmstead and a pond drawn onto the same heights.
name: hilly
description: Procedural hills, 800 m square, 40 m relief, farmland on them, red 2 m cloth at the origin
terrain:
  kind: procedural
  size_m: [800.0, 800.0]
  grid_n: 257
  seed: 7
  relief_m: 40.0
  feature_m: 220.0
  roughness: 2.6
  texture: {kind: grass, seed: 2, tile_m: 24.0, tile_px: 512, patch_variation: 0.2}
target:
  north_m: 0.0
  east_m: 0.0
  size_m: 2.0
scatter:
  - {kind: tree, count: 60, seed: 5, size_m: [5.0, 5.0, 9.0], keep_clear_m: 30.0}
  - {kind: tarp, count: 3, seed: 6, size_m: [2.5, 2.0, 0.1], color_rgb: [0.75, 0.33, 0.20], radius_m: 150.0, keep_clear_m: 40.0}
landscape:
  seed: 21
  season: 0.55
  fields: {size_m: [60.0, 180.0], orientation_deg: 35.0}
  roads: {paved: 1, track_fraction: 0.3}
  farmstead: {count: 1, distance_m: [100.0, 240.0]}
  ponds: {count: 1, radius_m: [8.0, 14.0], distance_m: [60.0, 220.0]}
