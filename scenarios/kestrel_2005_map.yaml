# kestrel_2005 (the thesis flight with a 2005 Kestrel's own error world) over farmland, rendered,
# with the operator's georeferenced map of it (the scene's map: another day, a georeferencing
# error drawn per run, docs/scenes.md) and the frames registered to it once a second
# (localization.registration; docs/registration.md): SIFT, and the gradient-structure patches
# (dense) where SIFT finds too few matches (the map is another season). The target is the scene's cloth at the origin;
# the start is kestrel_2005's, moved with it (thesis_orbit puts the cloth at 80 N, 60 E).
base: kestrel_2005.yaml
name: kestrel_2005_map
description: kestrel_2005 over farmland, rendered, frames registered to a georeferenced map at 1 Hz

initial: {north_m: -50.0, east_m: 0.0}

scene:
  file: farmland
  target: {north_m: 0.0, east_m: 0.0, size_m: 2.0}

# fallback: dense (and the registration defaults min_depression_deg 35, hold_s 1) were chosen on
# the development (tuning) seeds 1 and 2; the figures to report are the evaluation seeds'
# (100000 on; docs/registration.md, "Measured").
localization:
  registration: {enabled: true, rate_hz: 1.0, features: sift, fallback: dense}

estimators:
  - {name: true_average, kind: true_average}
  - {name: moving_average, kind: moving_average, params: {window: orbit}}
  - {name: rls, kind: rls}
  - {name: kalman, kind: kalman}
  - {name: map_registration, kind: map_registration}
