"""Results check under the tolerance rule: `python -m benchmarks.exact [--save FILE | --check FILE]`.

Flies the analytic golden cases (tests/data/golden/*-analytic.csv) and keeps a full-precision
record of each (:func:`sim.harness.tolerance.run_record`: metrics, samples rows, the 50 Hz
orbit-radius trace, events, termination, counts). ``--save FILE`` writes the records (gzipped
JSON with the environment); ``--check FILE`` compares this checkout's records with them under
the rule of :mod:`sim.harness.tolerance` (metrics 1e-6 m, samples 1e-5, discrete outcomes
identical) and prints, per case, the largest difference it saw. Exit 1 if any case breaks the rule.

``benchmarks/golden_records.json.gz`` holds the committed records; the golden test
(tests/test_golden.py) checks them too. A change that moves results by more than the rule says
so in its closing note, with the size, and re-saves the file.
"""

from __future__ import annotations

import gzip
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden"
RECORDS = ROOT / "benchmarks" / "golden_records.json.gz"
NAME = re.compile(r"(?P<scn>[a-z_]+)-seed(?P<seed>\d+)-(?P<dur>\d+)s-(?P<cam>rendered|analytic)\.csv")


def cases() -> list[str]:
    """Names of the analytic golden cases (``scenario-seedN-Ds-analytic``)."""
    return [p.stem for p in sorted(GOLDEN.glob("*-analytic.csv"))]


def fly_case(name: str):
    """The RunResult of one golden case, flown now."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario

    m = NAME.fullmatch(name + ".csv")
    if m is None:
        raise ValueError(f"{name!r} is not a golden case name (scenario-seedN-Ds-analytic|rendered)")
    scn = load_scenario(m["scn"], [f"seed={m['seed']}", f"duration_s={m['dur']}"])
    return run_scenario(scn, render=m["cam"] == "rendered")


def records(names: list[str] | None = None) -> dict[str, dict]:
    from sim.harness.tolerance import run_record

    return {n: run_record(fly_case(n)) for n in (names or cases())}


# the packages whose versions move last bits (numpy's kernels, JSBSim's integrators, filterpy, OpenCV)
PACKAGES = ("numpy", "scipy", "jsbsim", "filterpy", "opencv-python-headless", "pymap3d")


def environment() -> dict[str, str]:
    """Python and the versions of PACKAGES (printed beside a failed check: last bits move with them)."""
    import platform
    from importlib import metadata

    env = {"python": platform.python_version(), "machine": platform.machine()}
    for p in PACKAGES:
        try:
            env[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            env[p] = "-"
    return env


# Stored resolution: samples and the radius trace are kept to 1e-9 (the rule's tolerances are 1e-5
# and 1e-6), the metrics at full precision; the file is about half the size of full precision.
STORED_DECIMALS = 9


def _rounded(x):
    if isinstance(x, float) and x == x and abs(x) != float("inf"):
        return round(x, STORED_DECIMALS)
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v) for v in x]
    return x


def save(path: Path, recs: dict[str, dict]) -> None:
    recs = {
        n: {**r, "samples": _rounded(r["samples"]), "orbit_radius_errors_m": _rounded(r["orbit_radius_errors_m"])} for n, r in recs.items()
    }
    data = json.dumps({"environment": environment(), "records": recs}, separators=(",", ":"), allow_nan=True)
    with gzip.open(path, "wt", encoding="utf-8", compresslevel=9) as f:
        f.write(data)


def load(path: Path) -> dict:
    with gzip.open(path, "rt", encoding="utf-8") as f:
        return json.load(f)


def check(path: Path, recs: dict[str, dict], out=print) -> bool:
    """Compare ``recs`` with the records saved in ``path``; print one line per case (and its
    problems); True when every case keeps the rule."""
    from sim.harness.tolerance import compare_records

    saved = load(path)
    want, was = saved["records"], saved.get("environment", {})
    ok = True
    for name in sorted(set(want) | set(recs)):
        if name not in recs or name not in want:
            out(f"FAIL {name}: {'not flown now' if name not in recs else 'no saved record'}")
            ok = False
            continue
        c = compare_records(want[name], recs[name])
        out(f"{'OK  ' if c.ok else 'FAIL'} {name}: {c.summary()}")
        for p in c.problems:
            out(f"       {p}")
        ok &= c.ok
    moved = {k: (was.get(k, "?"), v) for k, v in environment().items() if was.get(k) != v}
    if not ok and moved:
        out(
            "the environment differs from the one the records were saved in ("
            + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in moved.items())
            + ")"
        )
    return ok


def main(argv: list[str]) -> int:
    if len(argv) not in (0, 2) or (argv and argv[0] not in ("--save", "--check")):
        print("usage: python -m benchmarks.exact [--save FILE | --check FILE]", file=sys.stderr)
        return 2
    recs = records()
    if not argv:
        for name, r in recs.items():
            print(f"{name}: {len(r['samples'])} samples, {r['termination']}")
        return 0
    path = Path(argv[1])
    if argv[0] == "--save":
        save(path, recs)
        print(f"saved {len(recs)} records to {path}")
        return 0
    return 0 if check(path, recs) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
