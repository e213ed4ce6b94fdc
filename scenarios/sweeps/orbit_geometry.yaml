# Orbit geometry: thesis_orbit flown at 30, 50 and 80 m radius and 40, 60 and
# 100 m altitude (the thesis flew 50 m at 60 m), 3 seeds per point, analytic
# camera, in the thesis's 5 mph wind with its Table 4.1 errors.
#
# What it shows: how the look-down geometry trades the error sources. A
# wider orbit lowers the gimbal elevation and stretches every angular error
# (attitude, gimbal, pixel) over a longer slant range, so the raw scatter
# grows with the radius (medians [95 % interval] over the evaluation seeds
# 100000-100002, `--seed-start 100000`: raw p95 12.7 [11.3, 13.3] m at 30 m
# radius / 40 m up, 24.3 [21.0, 25.8] m at 80 m radius). The filtered error
# follows the crab-angle bias of the wind, which scales with the ground distance
# to the target, i.e. the radius (true average 3.1-3.6 m at 30 m, 6.5-6.7 m at
# 80 m); altitude matters less. (On the tuning seeds 0-2: raw p95 14 m and 24 m
# on seed 0; true average 2.3-2.6 m and 7.0-7.3 m.)
#
# The aircraft starts as in thesis_orbit (60 m up, 50 m south of the cloth,
# heading west) and climbs, descends or widens onto the commanded orbit in
# its first orbit; the orbit metrics skip the first mission.orbit.settle_s
# (30 s). The 240 s flight gives 16 (30 m) to 6 (80 m) orbits.
#
#   uavloc sweep scenarios/sweeps/orbit_geometry.yaml --workers 2
scenario: thesis_orbit
grid:
  mission.orbit.radius_m: [30, 50, 80]
  mission.altitude_m: [40, 60, 100]
seeds: 3
