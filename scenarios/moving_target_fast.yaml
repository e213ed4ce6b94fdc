# moving_target at the speed limit: the cloth at 5 m/s. In 240 s it covers 1.2 km, more
# than the 1 km field, so it drives a rectangular loop (waypoints, at_end: loop): 400 m
# north, 250 m east, 400 m south, 250 m west, turning at t = 80, 130 and 210 s; at 240 s it
# is 30 s into the last leg. A constant-velocity filter is exact on the legs and lags in
# the turns; the figures in docs/localization_methods.md ("Moving targets").
base: moving_target.yaml
name: moving_target_fast
description: moving_target at 5 m/s around a 400 m x 250 m rectangle (waypoint loop)

initial: {north_m: -300.0, east_m: -100.0, altitude_m: 60.0, heading_deg: 270.0, airspeed_mps: 13.0}

scene:
  target:
    north_m: -250.0
    east_m: -100.0
    motion:
      kind: waypoints
      speed_mps: 5.0
      waypoints_ne_m: [[150.0, -100.0], [150.0, 150.0], [-250.0, 150.0]]
      at_end: loop

# In the turns a constant-velocity filter's innovations grow; with a small q_mps2 and the
# default gate it rejected every measurement after the first turn and coasted off (q 0.01
# gated: 1.2 km median final error, before cv_kalman's re-acquisition). q 0.3 without gating
# follows the turns.
# imm: a near-constant-velocity model and a manoeuvre model (docs/estimator_methods.md). The
# orbit follows it (it followed cv_kalman before): a smoother orbit centre gives better frames
# to every estimator (docs/localization_methods.md, "Moving targets"). r_m2 400: the ground
# points' errors are correlated over seconds (lag-1 correlation about 0.5 at 5 Hz, a tail of
# 0.2-0.4 for 4-8 s), so a white R of 100 over-weights each frame; sojourn 120 s / 5 s: long
# straight legs, short turns. The imm and its parameters, and cv_kalman's q 0.3 without a gate,
# were chosen on the tuning seeds 0-19 (and 1-10): report them on the evaluation seeds
# (uavloc compare --eval, seeds 100000 on), which no tuning looked at: imm 4.22 [2.32, 7.00] m
# median [95 % interval], seeds 100000-100019 (goal 5 m: undecided).
estimators:
  - {name: true_average, kind: true_average}
  - {name: moving_average, kind: moving_average, params: {window: orbit}}
  - {name: rls, kind: rls}
  - {name: kalman, kind: kalman}
  - {name: cv_kalman, kind: cv_kalman, params: {r_m2: 100.0, q_mps2: 0.3, gate_chi2: null}}
  - {name: imm, kind: imm, params: {r_m2: 400.0, q_cv_mps2: 0.005, q_manoeuvre_mps2: 0.5,
                                    sojourn_cv_s: 120.0, sojourn_manoeuvre_s: 5.0}}

mission:
  center_estimator: imm
