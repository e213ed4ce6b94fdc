# The thesis's setting: a flat grass field (altitude 0 = the UAV's calibrated
# zero, as eq. 3.13 assumes) with the red cloth at the origin, a few trees and
# two reddish things for the segmentation to reject.
name: flat_field
description: Flat 1 km grass field, red 2 m cloth at the origin, trees, a reddish car and tarp
terrain:
  kind: flat
  size_m: [1000.0, 1000.0]
  grid_n: 201            # 5 m vertex spacing: carries the large-scale colour patches
  texture: {kind: grass, seed: 1, tile_m: 24.0, tile_px: 512, patch_variation: 0.22, patch_scale_m: 30.0}
target:
  north_m: 0.0
  east_m: 0.0
  size_m: 2.0
  color_rgb: [0.85, 0.06, 0.05]
objects:
  - {kind: box, north_m: 38.0, east_m: -31.0, size_m: [4.2, 1.8, 1.5], yaw_deg: 30.0, color_rgb: [0.55, 0.13, 0.10]}
  - {kind: tarp, north_m: -62.0, east_m: 48.0, size_m: [3.0, 2.0, 0.1], yaw_deg: 15.0, color_rgb: [0.78, 0.36, 0.18]}
  - {kind: building, north_m: 120.0, east_m: 90.0, size_m: [12.0, 8.0, 5.0], yaw_deg: 10.0}
scatter:
  - {kind: tree, count: 40, seed: 3, size_m: [5.0, 5.0, 9.0], radius_m: 250.0, keep_clear_m: 30.0}
