# Monte Carlo over the Table 4.1 error magnitudes (thesis ch. 4): 40 Latin
# hypercube samples of six telemetry / sensor error sizes, each around the
# thesis value, 2 seeds per sample (the seed draws the per-run biases and the
# noise), thesis_orbit otherwise unchanged, analytic camera.
#
# What it shows: which error magnitude the localization error is sensitive to
# in closed loop. The results rows carry the six sampled values as columns
# (results.csv), so a regression of e.g. raw_p95_error_m or
# true_average_final_error_m on them ranks the sources; chapter 4's
# linearised budget (`uavloc sensitivity`) puts roll and altitude first.
#
# Thesis values (Table 4.1 read as 95 % bounds, 1 sigma = U / 2, as in
# scenarios/thesis_orbit.yaml): attitude noise 1.5 deg + bias 2 deg, baro
# bias 3.46 m, gimbal bias 0.25 deg, pixel noise 2.5 px, GPS noise 2.5 m.
#
#   uavloc sweep scenarios/sweeps/monte_carlo_table_4_1.yaml --workers 2
scenario: thesis_orbit
seeds: 2
random:
  samples: 40
  method: lhs
  seed: 0
  keys:
    telemetry.attitude.static_deg.noise_sigma: {uniform: [0.5, 3.0]}
    telemetry.attitude.static_deg.bias_sigma: {normal: [2.0, 0.4]}
    telemetry.baro_altitude_m.bias_sigma: {uniform: [0.0, 6.9]}
    gimbal.bias_sigma_deg: {uniform: [0.0, 0.5]}
    camera.pixel_noise_px: {uniform: [0.0, 5.0]}
    telemetry.gps.horizontal_m.noise_sigma: {uniform: [0.0, 5.0]}
