# No telemetry errors, no wind: what is left is rendering, segmentation and
# the flat-ground model itself. Every filter should end within 0.5 m.
base: thesis_orbit.yaml
name: ideal
description: Thesis geometry with perfect telemetry, no wind, no latency
duration_s: 120
wind:
  steady: {speed_mps: 0.0}
telemetry:
  heading_source: "true"   # quoted: bare true is a YAML boolean
  latency_s: 0.0
  gps: {rate_hz: 5.0, horizontal_m: {noise_sigma: 0.0, bias_sigma: 0.0}}
  baro_altitude_m: {noise_sigma: 0.0, bias_sigma: 0.0}
  attitude:
    static_deg: {noise_sigma: 0.0, bias_sigma: 0.0}
    dynamic_deg: {noise_sigma: 0.0, bias_sigma: 0.0}
gimbal:
  bias_sigma_deg: 0.0
camera:
  pixel_noise_px: 0.0
