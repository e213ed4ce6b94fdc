"""`uavloc flight-check`: fly the aircraft's acceptance manoeuvres and print their figures."""

from __future__ import annotations

from sim.cli.common import FittedTable, table_console

import argparse


def add_parser(sub) -> None:
    p = sub.add_parser(
        "flight-check",
        help="trim, climb, orbits (calm, wind, turbulence) and a waypoint square: the Zagi's measured figures",
        description="Fly the aircraft acceptance manoeuvres of docs/aircraft.md (the tests fly the same ones) "
        "and print trim, climb, orbit-tracking and waypoint figures.",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from rich.table import Table

    from sim.vehicle.flight import flight_check

    t = Table(title="Zagi flight check (60 m, 50 m orbit, 13 m/s)")
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_column("unit")
    for figure, value, unit in flight_check():
        t.add_row(figure, f"{value:.3g}" if abs(value) < 100 else f"{value:.0f}", unit)
    table_console().print(FittedTable(t))
    return 0
