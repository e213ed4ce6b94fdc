# Hilly terrain: the target lies on a slope above the home altitude, so the
# flat-ground assumption of eq. 3.13 is broken and estimates are biased.
base: thesis_orbit.yaml
name: hilly
description: Thesis flight over hills; the flat-ground assumption is broken
scene:
  file: hilly
  target: {north_m: 80.0, east_m: 60.0}
