# Procedural hills (seeded): the target lies on a slope, so the flat-ground
# assumption of eq. 3.13 is broken. 257 x 257 vertices over 800 m (3.1 m cells).
name: hilly
description: Procedural hills, 800 m square, 40 m relief, red 2 m cloth at the origin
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
