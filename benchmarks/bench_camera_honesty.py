"""The analytic camera's honesty: frame agreement with the rendered camera on every shipped scenario.

``python -m benchmarks camera_honesty`` (also in ``make bench-all``) flies each ``scenarios/*.yaml``
rendered for 60 s on seeds 77 and 78 (seeds no test uses) with the probe of
:mod:`sim.experiments.camera_honesty` beside the rendered camera, prints the table by scenario with
the disagreeing frames by cause, and returns each scenario's agreement (a ratio, not pass / fail;
the standing check is ``tests/test_camera_honesty.py``, slow, on seeds 1 and 2).
"""

from __future__ import annotations

SEEDS = (77, 78)
DURATION_S = 60.0


def run() -> list[tuple[str, float, str]]:
    from sim.experiments.camera_honesty import measure, shipped_scenarios, table

    rows = [measure(name, seed, DURATION_S) for name in shipped_scenarios() for seed in SEEDS]
    print(f"\ncamera honesty, {DURATION_S:.0f} s rendered, seeds {' '.join(map(str, SEEDS))}:")
    print(table(rows))
    out = []
    for name in dict.fromkeys(m["scenario"] for m in rows):
        ms = [m for m in rows if m["scenario"] == name]
        n, k = sum(m["frames"] for m in ms), sum(m["agree"] for m in ms)
        out.append((f"{name}: frames agreeing", 100.0 * k / max(n, 1), f"% of {n}"))
    return out


if __name__ == "__main__":
    for figure, value, unit in run():
        print(f"  {figure:<40} {value:8.2f} {unit}")
