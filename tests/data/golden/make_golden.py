import sys
from pathlib import Path

from sim.config.scenario import load_scenario
from sim.loop import run_scenario
from sim.output.run_folder import samples_frame

CASES = [
    ("thesis_orbit", 1, 60, False),
    ("thesis_orbit", 2, 30, False),
    ("search_and_orbit", 1, 120, False),
    ("turbulence", 1, 40, False),
    ("hilly", 1, 40, False),
    ("crosswind", 3, 30, False),
    ("thesis_orbit", 1, 20, True),
    ("hilly", 1, 15, True),
]
out = Path(sys.argv[1])
for name, seed, dur, render in CASES:
    scn = load_scenario(name, [f"seed={seed}", f"duration_s={dur}"])
    res = run_scenario(scn, render=render)
    f = out / f"{name}-seed{seed}-{dur}s-{'rendered' if render else 'analytic'}.csv"
    samples_frame(res).to_csv(f, index=False, float_format="%.6f")
    print(f, len(res.samples))
