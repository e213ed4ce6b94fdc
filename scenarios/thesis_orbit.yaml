# The thesis flight (Redding 2005, ch. 5): a Zagi at 60 m and 13 m/s orbits a
# red cloth at 50 m radius in a 5 mph (2.24 m/s) wind, imaging it about five
# times a second. Telemetry errors follow Table 4.1 read as 95 % bounds
# (1 sigma = U / 2), split into white noise and a per-run constant bias; the
# heading reported is the GPS ground course, wrong by the crab angle.
name: thesis_orbit
description: Thesis flight, 60 m / 50 m orbit / 13 m/s, 5 mph wind, Table 4.1 errors, GPS course as heading
seed: 1
duration_s: 240

initial: {north_m: 30.0, east_m: 60.0, altitude_m: 60.0, heading_deg: 270.0, airspeed_mps: 13.0}

wind:
  steady: {speed_mps: 2.24, from_deg: 270.0}

telemetry:
  rate_hz: 10.0
  heading_source: gps_course
  latency_s: 0.1
  gps:
    rate_hz: 1.0
    horizontal_m: {noise_sigma: 2.5, bias_sigma: 0.0}   # U = 5 m, bias common to UAV and target
  baro_altitude_m: {noise_sigma: 2.0, bias_sigma: 3.46}  # U = 8 m -> sigma 4 m
  attitude:
    static_deg: {noise_sigma: 1.5, bias_sigma: 2.0}     # U = 5 deg -> sigma 2.5 deg
    dynamic_deg: {noise_sigma: 3.0, bias_sigma: 4.0}    # U = 10 deg -> sigma 5 deg

gimbal:
  bias_sigma_deg: 0.25      # U = 0.5 deg: a constant servo error per run, no servo feedback

camera:
  rate_hz: 5.0
  pixel_noise_px: 2.5                                   # U = 5 px (used with --no-render)

scene:
  file: flat_field
  target: {north_m: 80.0, east_m: 60.0, size_m: 2.0}

mission:
  start_mode: orbit
  altitude_m: 60.0
  airspeed_mps: 13.0
  orbit: {radius_m: 50.0, direction: cw, initial_guess_error_m: [12.0, -8.0]}
  center_estimator: true_average   # the most stable estimate (thesis 5, Fig. 5.3)
