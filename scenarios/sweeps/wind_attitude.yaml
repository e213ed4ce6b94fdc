# The thesis wind x sensor-noise sweep (README, "Example sweep"): thesis_orbit
# flown in 0, 5 mph (2.24 m/s) and 5 m/s of wind with 0, 1.5 and 3 deg of
# white attitude noise (1 sigma), 5 seeds per point, analytic camera.
#
# What it shows: attitude noise widens the raw scatter but hardly moves the
# filtered estimates (an orbit averages it out), while the wind does not
# average out: with the GPS ground course reported as heading, the crab angle
# rotates the estimate the same way on both crosswind legs, so the filtered
# error grows with the wind (true average, median over the evaluation seeds 100000-100004:
# 4.20-4.25 m at 5 mph, 9.76-9.80 m at 5 m/s; with their intervals in the README).
#
#   uavloc sweep scenarios/sweeps/wind_attitude.yaml --workers 2 --seed-start 100000   # evaluation seeds
#   uavloc sweep scenarios/sweeps/wind_attitude.yaml --workers 2                       # tuning seeds 0-4
scenario: thesis_orbit
grid:
  wind.steady.speed_mps: [0, 2.24, 5]
  telemetry.attitude.static_deg.noise_sigma: [0, 1.5, 3]
seeds: 5
