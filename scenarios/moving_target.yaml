# Beyond the thesis: the cloth moves. The thesis flight (thesis_orbit) around a target
# walking north at 2 m/s, constant velocity. The orbit centre follows cv_kalman, a
# constant-velocity Kalman filter that predicts the target to the ground station's time;
# the thesis's four filters run beside it for comparison (they average a moving target,
# so they lag behind it by about speed x elapsed time / 2).
#
# The path: from (-200, 60) m north for 240 s to (280, 60) m, inside the 1 km field with
# room for the 50 m orbit (sim.world refuses a path that leaves the scene).
# At 5 m/s see moving_target_fast.yaml (a waypoint loop that turns back).
base: thesis_orbit.yaml
name: moving_target
description: thesis_orbit around a target walking north at 2 m/s; the orbit follows cv_kalman

initial: {north_m: -250.0, east_m: 60.0, altitude_m: 60.0, heading_deg: 270.0, airspeed_mps: 13.0}

scene:
  target:
    north_m: -200.0
    east_m: 60.0
    motion: {kind: constant_velocity, speed_mps: 2.0, heading_deg: 0.0}

estimators:
  - {name: true_average, kind: true_average}
  - {name: moving_average, kind: moving_average, params: {window: orbit}}
  - {name: rls, kind: rls}
  - {name: kalman, kind: kalman}
  # q_mps2 0.005: the code default 0.2 follows the orbit-periodic errors (7.1 m median final
  # error against 2.6 m on tuning seeds; docs/localization_methods.md, "Moving targets"). Tuned
  # on the tuning seeds 1-10 (q 0.2 / 0.05 / 0.02 / 0.01 / 0.005 riding along; checked on 0-19
  # and 1-12): report it on the evaluation seeds (uavloc compare --eval, seeds 100000 on), which
  # no tuning looked at: 1.25 [0.71, 1.88] m median [95 % interval], seeds 100000-100019.
  - {name: cv_kalman, kind: cv_kalman, params: {r_m2: 100.0, q_mps2: 0.005}}

mission:
  center_estimator: cv_kalman

# The crab-angle bias of the GPS-course heading (about 5-7 m here) does not average out and a
# tracker cannot average it either: estimate the wind and correct the heading (without: 5.2 m;
# chosen on the tuning seeds 1-10, as q_mps2 above).
localization: {wind: estimate}
