"""Moving targets: final errors of every estimator over seeds (docs/localization_methods.md, "Moving targets").

    PYTHONPATH=. python -m sim.experiments.moving moving_target --seeds 1-12 --jobs 2 [--set key=value ...] [--json PATH]

Analytic camera (``--no-render``), the scenario's duration; prints the median (and max) over the
seeds of each estimator's ``final_error_m`` and ``rms_error_m`` (metrics.json).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def run_one(args) -> dict:
    name, seed, sets = args
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics

    scn = load_scenario(name, [f"seed={seed}", *sets])
    m = compute_metrics(run_scenario(scn, render=False))
    return {"seed": seed, "termination": m["termination"], "estimators": m["estimators"]}


def seeds_of(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def measure(name: str, seeds, sets=(), jobs: int = 2) -> dict:
    """{estimator: {"final_median_m", "final_max_m", "rms_median_m"}} and the runs."""
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        runs = list(ex.map(run_one, [(name, s, tuple(sets)) for s in seeds]))
    table = {}
    for est in runs[0]["estimators"]:
        fin = np.array([r["estimators"][est]["final_error_m"] or np.nan for r in runs], float)
        rms = np.array([r["estimators"][est]["rms_error_m"] or np.nan for r in runs], float)
        table[est] = {
            "final_median_m": float(np.nanmedian(fin)),
            "final_max_m": float(np.nanmax(fin)),
            "rms_median_m": float(np.nanmedian(rms)),
        }
    return {"table": table, "runs": runs}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", default="moving_target")
    p.add_argument("--seeds", default="1-12")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--set", dest="sets", action="append", default=[])
    p.add_argument("--json", metavar="PATH", help="also write every seed's final and rms errors (JSON)")
    a = p.parse_args(argv)
    res = measure(a.scenario, seeds_of(a.seeds), a.sets, a.jobs)
    if a.json:
        per_seed = [
            {
                "seed": r["seed"],
                "termination": r["termination"],
                "final_error_m": {k: v["final_error_m"] for k, v in r["estimators"].items()},
                "rms_error_m": {k: v["rms_error_m"] for k, v in r["estimators"].items()},
            }
            for r in res["runs"]
        ]
        Path(a.json).write_text(json.dumps({"scenario": a.scenario, "sets": a.sets, "table": res["table"], "runs": per_seed}, indent=1))
    terms = Counter(r["termination"] for r in res["runs"])  # how many runs ended how (a lost flight shows here)
    print(f"{a.scenario} {' '.join(a.sets)} seeds {a.seeds}: terminations {dict(sorted(terms.items()))}")
    print(f"{'estimator':16s} {'final median':>12s} {'final max':>10s} {'rms (2nd half) median':>22s}")
    for est, row in res["table"].items():
        print(f"{est:16s} {row['final_median_m']:12.2f} {row['final_max_m']:10.2f} {row['rms_median_m']:22.2f}")


if __name__ == "__main__":
    main()
