"""Bit-exactness check: `python -m benchmarks.exact [--save FILE | --check FILE]`.

Flies the analytic golden cases (tests/data/golden/*-analytic.csv) and hashes every
float of the results at full precision (repr): samples rows, the 50 Hz orbit radius
errors (a trace of the closed-loop trajectory), events and termination. The golden
test compares 6 printed decimals; this compares all 17 digits, so a change that only
moves last bits shows up here first.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
from pathlib import Path

GOLDEN = Path(__file__).resolve().parents[1] / "tests" / "data" / "golden"
NAME = re.compile(r"(?P<scn>[a-z_]+)-seed(?P<seed>\d+)-(?P<dur>\d+)s-(?P<cam>rendered|analytic)\.csv")


def _digest(res) -> str:
    h = hashlib.sha256()
    for row in res.samples:
        h.update(repr(sorted((k, repr(v)) for k, v in row.items())).encode())
    h.update(repr([repr(x) for x in res.orbit_radius_errors_m]).encode())
    h.update(repr(res.events).encode())
    h.update(repr((res.termination, res.frames, res.detections, repr(res.sim_time_s))).encode())
    return h.hexdigest()


def digests() -> dict[str, str]:
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario

    out = {}
    for p in sorted(GOLDEN.glob("*-analytic.csv")):
        m = NAME.fullmatch(p.name)
        scn = load_scenario(m["scn"], [f"seed={m['seed']}", f"duration_s={m['dur']}"])
        out[p.stem] = _digest(run_scenario(scn, render=False))
    return out


# the packages whose versions move last bits (numpy's kernels, JSBSim's integrators, filterpy, OpenCV)
PACKAGES = ("numpy", "scipy", "jsbsim", "filterpy", "opencv-python-headless", "pymap3d")


def environment() -> dict[str, str]:
    """Python and the versions of PACKAGES: digests are only comparable within one environment."""
    import platform
    from importlib import metadata

    env = {"python": platform.python_version(), "machine": platform.machine()}
    for p in PACKAGES:
        try:
            env[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            env[p] = "-"
    return env


def main(argv: list[str]) -> int:
    d = digests()
    env = environment()
    if len(argv) == 2 and argv[0] == "--save":
        Path(argv[1]).write_text(json.dumps({"environment": env, "digests": d}, indent=1))
    if len(argv) == 2 and argv[0] == "--check":
        saved = json.loads(Path(argv[1]).read_text())
        want, was = (saved["digests"], saved.get("environment", {})) if "digests" in saved else (saved, {})
        bad = [k for k in want if want[k] != d.get(k)]
        for k in sorted(d):
            print(f"{'OK  ' if k not in bad else 'DIFF'} {k}")
        moved = {k: (was.get(k, "?"), v) for k, v in env.items() if was.get(k) != v}
        if bad and moved:
            print("the environment differs from the one the digests were saved in ("
                  + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in moved.items()) + "): last bits can move with "
                  "these; to check a change, --save the digests of its parent commit here and --check against them")
        return 1 if bad else 0
    for k, v in d.items():
        print(v[:16], k)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
