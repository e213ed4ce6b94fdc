# The full mission of thesis 2.5: fly a lawnmower search over the target's
# general area, orbit the first estimate on first detection, and let the
# orbit centre follow the filtered estimate.
base: thesis_orbit.yaml
name: search_and_orbit
description: Lawnmower search, detection, then an orbit that follows the estimate
duration_s: 360
initial: {north_m: -140.0, east_m: -120.0, altitude_m: 60.0, heading_deg: 0.0}
scene:
  target: {north_m: 35.0, east_m: -20.0}
mission:
  start_mode: search
  search: {center_ne_m: [0.0, 0.0], width_m: 240.0, height_m: 240.0, line_spacing_m: 60.0, heading_deg: 0.0}
tracker:
  search_az_deg: 0.0
  search_el_deg: 70.0
