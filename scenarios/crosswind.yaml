# A strong steady crosswind with GPS course reported as heading: the crab
# angle becomes heading error (thesis ch. 5). Compare with the thesis's correction,
# `--set mission.reject_crosswind_deg=30 --set "operator.wind_forecast={speed_mps: 5, from_deg: 270}"`
# (the rejection uses the wind the operator was told, never the true one).
base: thesis_orbit.yaml
name: crosswind
description: 5 m/s wind from the west, GPS course as heading
wind:
  steady: {speed_mps: 5.0, from_deg: 270.0}
