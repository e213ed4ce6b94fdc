"""`python -m benchmarks [NAME ...]`: run every ``benchmarks/bench_*.py`` and print its figures.

Each module exposes ``run() -> list[tuple[str, float, str]]`` rows of
(figure, value, unit); figures are per-unit costs or ratios, never pass/fail.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    names = sorted(m.name for m in pkgutil.iter_modules([str(Path(__file__).parent)]) if m.name.startswith("bench_"))
    if argv:
        names = [n for n in names if any(a in n for a in argv)]
    for name in names:
        mod = importlib.import_module(f"benchmarks.{name}")
        t0 = time.perf_counter()
        rows = mod.run()
        print(f"\n== {name} ({time.perf_counter() - t0:.1f} s)")
        width = max((len(r[0]) for r in rows), default=10)
        for figure, value, unit in rows:
            print(f"  {figure:<{width}}  {value:>14.4g}  {unit}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
