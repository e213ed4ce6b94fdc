# A heightmap read from an image: scenes/data/ridge_65.png (8-bit grayscale,
# row 0 = north edge, column 0 = west edge), white = height_scale_m.
name: ridge_png
description: A north-south ridge from a 65 x 65 PNG heightmap over 640 m; the cloth on its west flank
terrain:
  kind: heightmap
  file: data/ridge_65.png
  size_m: [640.0, 640.0]
  height_scale_m: 30.0
  texture: {kind: grass, seed: 4}
target:
  north_m: 20.0
  east_m: -15.0
  size_m: [2.0, 1.5]
  yaw_deg: 35.0
