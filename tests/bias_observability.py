"""Measure which telemetry biases one orbit (cw) and cw + ccw make observable (docs/estimator_methods.md).

Run from the repository root:  python tests/bias_observability.py
Prints, for each flight plan, the singular values of the whitened reprojection Jacobian
(sigma_px = 1 px; columns: north, east in m, roll, pitch, heading, az, el in deg, alt in m),
the rank and condition number, the null-space directions, and the posterior sigma and the largest
correlations with the default priors (5 deg, 10 m). The 50 m orbit at 60 m, 13 m/s, 5 Hz, 120 s per
direction of tests/orbit_synth.py.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from localization.estimators.bias_ls import BiasLS, observability, stack_observations  # noqa: E402 (after the sys.path lines above (run as a script))
from orbit_synth import K, MOUNT, concat, observations, orbit_truth  # noqa: E402 (after the sys.path lines above (run as a script))


def plans(wander_m: float):
    cw = orbit_truth(120.0, direction=+1, wander_m=wander_m)
    ccw = orbit_truth(120.0, direction=-1, t0=120.0, wander_m=wander_m)
    return {"cw": cw, "cw+ccw": concat(cw, ccw)}


def report(out=sys.stdout) -> None:
    np.set_printoptions(precision=3, suppress=True, linewidth=140)
    for wander in (0.0, 10.0):
        for name, tr in plans(wander).items():
            frames = stack_observations(observations(tr))
            ob = observability(frames, np.zeros(8), K, MOUNT, sigma_px=1.0)
            print(f"\n== {name}, gimbal tracking error {wander:g} m ({len(frames)} frames) ==", file=out)
            print("names           ", ob.names, file=out)
            print("singular values ", ob.singular_values, file=out)
            print(f"rank {ob.rank} of {len(ob.names)}, condition {ob.condition:.3g}", file=out)
            for v in ob.null_space:
                print("null direction  ", v, file=out)
            print("posterior sigma ", ob.sigma, file=out)
            C = ob.correlation
            pairs = sorted(((abs(C[i, j]), ob.names[i], ob.names[j], C[i, j]) for i in range(len(C)) for j in range(i)), reverse=True)[:4]
            print("top correlations", [(a, b, round(c, 3)) for _, a, b, c in pairs], file=out)
    # recovery and cost of the estimator itself
    bias = dict(roll=3.0, el=1.0, alt=5.0)
    for wander in (0.0, 10.0):
        for name, tr in plans(wander).items():
            obs = observations(tr, np.random.default_rng(1), bias=bias, pixel_sigma=1.0)
            est = BiasLS(sigma_px=1.0)
            t0 = time.perf_counter()
            for o in obs:
                est.update(o)
            dt = time.perf_counter() - t0
            b, s = est.biases, est.bias_sigmas
            print(
                f"\nrecovery {name}, wander {wander:g} m: target {est.estimate(0)[:2]}, "
                f"{est.n_fits} refits, {1e3 * dt / len(obs):.2f} ms per update",
                file=out,
            )
            for k, true in (("roll_deg", 3.0), ("el_deg", 1.0), ("alt_m", 5.0)):
                print(f"  {k}: {b[k]:.3f} +- {s[k]:.3f} (true {true}, error {100 * (b[k] - true) / true:+.1f} %)", file=out)


if __name__ == "__main__":
    report()
