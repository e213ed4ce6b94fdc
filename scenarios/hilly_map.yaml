# hilly (the thesis flight over 40 m of procedural hills, the target on a slope) rendered, with the
# operator's georeferenced map of it (the scene's map: orthophoto + elevation model, another day, a
# georeferencing error drawn per run, docs/scenes.md) and the frames registered to it once a second
# (localization.registration; docs/registration.md): SIFT, and the gradient-structure patches (dense)
# where SIFT finds too few matches. On relief the registered pose is solved by PnP against the
# elevation model; with localization.ground: terrain (the compare method registered_pose_terrain)
# the line of sight from that pose meets the elevation model instead of the flat ground.
base: hilly.yaml
name: hilly_map
description: hilly, rendered, frames registered to a georeferenced map (orthophoto + DEM) at 1 Hz

# The frames are seen from about 35 m above the slope (kestrel_2005_map: 60 m), so a footprint holds
# about a third of the ground: the dense matcher takes about 80 patches of 16 px and more (kestrel_2005_map:
# 40 of 32 px and more), and a registered pose more than 3 sigmas of the window's assumed telemetry errors from
# the telemetry's is rejected (pose_off_prior: a PnP on few, nearly coplanar inliers can be far off). Chosen on
# the development seeds 1 and 2. The telemetry's attitude (8-9 deg off) turns and scales the rectified frame
# against the map: the dense matcher also tries it turned by up to 12 deg and scaled within 1.23, judging the
# 10 best global peaks (docs/registration.md, "The share on hilly_map"; development seeds 1-3).
localization:
  registration:
    enabled: true
    rate_hz: 1.0
    features: sift
    fallback: dense
    dense_patches: 80
    dense_min_patch_px: 16
    dense_turn_deg: 12.0
    dense_scale_max: 1.23
    dense_candidates: 10
    pose_gate_sigma: 3.0

estimators:
  - {name: true_average, kind: true_average}
  - {name: moving_average, kind: moving_average, params: {window: orbit}}
  - {name: rls, kind: rls}
  - {name: kalman, kind: kalman}
  - {name: map_registration, kind: map_registration, params: {gate_center: median}}
