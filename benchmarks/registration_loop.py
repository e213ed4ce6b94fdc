"""The map registration in the closed loop (issue #24; docs/registration.md): rendered 240 s flights of
kestrel_2005_map and hilly_map over seeds, each flown by ``uavloc run`` (metrics.json), and per case
the median final horizontal error of each method with its 95 % bootstrap interval, and the share of
the registration tries that registered (per seed and pooled over the tries).

    python -m benchmarks.registration_loop --eval --seeds 10 --workers 2 --out runs/registration_loop

Methods (one flight can report several: the orbit follows true_average in each):

- ``thesis``: the scenario as is, true_average (the thesis pipeline; flat ground);
- ``map_registration``: the same flight's map_registration estimator (the registered target fixes;
  on relief the registered PnP pose's line of sight met with the DEM);
- ``terrain``: ``localization.ground=terrain``, true_average (hilly_map only);
- ``registered_pose``: ``localization.registered_pose=true``, true_average (kestrel_2005_map);
- ``registered_pose_terrain``: the same with ``localization.ground=terrain`` (hilly_map);
- ``registered_pose_drop`` / ``registered_pose_terrain_drop``: the two above with
  ``localization.registration.unregistered=drop`` (only the frames with a registered pose reach the
  estimators).

Reruns into the same --out reuse the finished runs (their metrics.json). Prints, writes nothing but
the runs' folders.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

REGISTERED_POSE = "localization.registered_pose=true"
DROP = "localization.registration.unregistered=drop"


def _registered(name: str, *overrides: str) -> tuple:
    """The ``registered_pose`` flight ``name`` (the registered pose for every estimator, with
    ``overrides``) and its ``unregistered: drop`` twin ``name_drop``; true_average is the method."""
    return (
        (name, (REGISTERED_POSE, *overrides), {name: "true_average"}),
        (f"{name}_drop", (REGISTERED_POSE, *overrides, DROP), {f"{name}_drop": "true_average"}),
    )


AS_IS = ("as_is", (), {"thesis": "true_average", "map_registration": "map_registration"})

# case -> (scenario, flights: (flight name, overrides, {method: estimator}))
CASES = {
    "kestrel_2005_map": ("kestrel_2005_map", (AS_IS, *_registered("registered_pose"))),
    "hilly_map": (
        "hilly_map",
        (
            AS_IS,
            ("terrain", ("localization.ground=terrain",), {"terrain": "true_average"}),
            *_registered("registered_pose_terrain", "localization.ground=terrain"),
        ),
    ),
}


def _fly(scenario: str, seed: int, overrides: tuple, out: Path) -> dict:
    """metrics.json of ``uavloc run scenario --seed seed --set ...`` into ``out`` (reused when there)."""
    m = out / "metrics.json"
    if not m.exists():
        cmd = [sys.executable, "-c", "import sys; from sim.cli import main; sys.argv[0] = 'uavloc'; sys.exit(main())"]
        cmd += ["run", scenario, "--seed", str(seed), "--no-recording", "--no-plots", "--quiet", "--force", "--out", str(out)]
        for o in overrides:
            cmd += ["--set", o]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(m.read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--eval", action="store_true", help="the evaluation seeds (100000 on), else the tuning seeds (0 on)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--out", default="runs/registration_loop")
    a = ap.parse_args(argv)
    from sim.harness.stats import bootstrap_interval

    seeds = list(range(100_000 if a.eval else 0, (100_000 if a.eval else 0) + a.seeds))
    cases = [c.strip() for c in a.cases.split(",") if c.strip()]
    jobs = [(c, f, ov, s) for c in cases for f, ov, _ in CASES[c][1] for s in seeds]
    out = Path(a.out)
    with ThreadPoolExecutor(max_workers=a.workers) as pool:
        futs = {j: pool.submit(_fly, CASES[j[0]][0], j[3], j[2], out / j[0] / j[1] / str(j[3])) for j in jobs}
        metrics = {(j[0], j[1], j[3]): f.result() for j, f in futs.items()}
    print(f"seeds {seeds[0]}-{seeds[-1]} ({len(seeds)}), rendered, final horizontal error, m: median [95 % bootstrap interval]\n")
    for c in cases:
        print(f"## {c}\n")
        print("| method | median [95 % interval] | per seed |")
        print("|---|---|---|")
        for f, _, methods in CASES[c][1]:
            for meth, est in methods.items():
                vals = [metrics[(c, f, s)]["estimators"][est]["final_error_m"] for s in seeds]
                lo, hi = bootstrap_interval(vals)
                med = float(np.median(vals))
                print(f"| {meth} | {med:.2f} [{lo:.2f}, {hi:.2f}] | {', '.join(f'{v:.2f}' for v in vals)} |")
        regs = [metrics[(c, "as_is", s)]["registration"] for s in seeds]
        tried, ok = sum(r["tried"] for r in regs), sum(r["ok"] for r in regs)
        fails: dict = {}
        for r in regs:
            for k, n in r["failures"].items():
                fails[k] = fails.get(k, 0) + n
        shares = ", ".join(f"{100 * r['ok_share']:.0f}" for r in regs)
        print(f"\nregistered: {ok} / {tried} tries ({100.0 * ok / tried:.0f} %); per seed: {shares} %")
        print(f"failures: {', '.join(f'{k} {n}' for k, n in sorted(fails.items()))}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
