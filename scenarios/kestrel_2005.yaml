# The thesis flight (Redding 2005, ch. 5) with the error world of a real 2005 flight: a Kestrel 1.45
# class autopilot's own sensors and attitude estimator (telemetry.model: sensors, defaults of
# docs/sensors.md), heading = GPS course as the thesis used, a hobby pan-tilt gimbal screwed into a
# foam Zagi, a board camera calibrated with Bouguet's toolbox but with its lens distortion ignored
# (thesis 3.3), the image lagging the telemetry (thesis ch. 6), and an image clock that is not the
# autopilot's. Every value and its source: docs/sensors.md, "kestrel_2005". Nothing is tuned.
base: thesis_orbit.yaml
name: kestrel_2005
description: Thesis flight with Kestrel-class sensors + EKF, gimbal mount misalignment, calibration error, lens distortion, latency and image clock error

telemetry:
  model: sensors
  sensors:
    heading: gps_course          # thesis 4.2 / 5: the GPS ground course is the heading
    gps_predict: true
  latency_s: 0.2                 # image lags telemetry (thesis 6.2); 0.1-0.3 s
  compensate_latency: false      # the thesis paired each image with the newest telemetry
  clock: {offset_s: 0.033, jitter_sigma_s: 0.01}   # one NTSC frame; frame-grabber / OS stamping jitter

gimbal:
  bias_sigma_deg: 0.25                      # Table 4.1: servos accurate to 0.5 deg (U)
  mount_misalignment_deg: [1.0, 1.0, 1.0]   # hand-mounted hobby pan-tilt base in foam: ~1 deg per axis

camera:
  pixel_noise_px: 2.5                       # Table 4.1: 5 px (U)
  calibration_error: {fx_px: 5.0, fy_px: 5.0, ox_px: 4.0, oy_px: -3.0}   # 1 % focal, a few px of principal point
  distortion:
    lens_k1_k2_p1_p2_k3: [-0.08, 0.0, 0.0, 0.0, 0.0]   # "narrow angle" board lens, mild barrel
    calibrated_k1_k2_p1_p2_k3: [0.0, 0.0, 0.0, 0.0, 0.0]   # thesis 3.3: distortion ignored
