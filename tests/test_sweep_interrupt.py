"""Ctrl-C during a local multi-worker (Dask) sweep or study: uavloc's own short message, no Dask noise.

A terminal's Ctrl-C goes to the whole foreground process group, the worker processes included; the
subprocess test below reproduces that by running ``uavloc sweep`` in its own session and signalling
the group (and ``kill -INT`` of the parent alone). Every test starts a local Dask cluster.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[1]
UAVLOC = Path(sys.executable).with_name("uavloc")
N_RUNS = 24


def _finished_lines(path: Path) -> list[str]:
    if not path.exists():
        return []
    text = path.read_text()
    return text.splitlines()[: text.count("\n")]  # whole lines only: the last may be half written


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("to_group", [True, False], ids=["ctrl-c", "kill-int-parent"])
def test_interrupted_sweep_is_quiet_keeps_rows_and_exits_130(tmp_path, to_group):
    out = tmp_path / "sw"
    # runs long enough (~0.5 s each) that the sweep is still going when the first row is seen: with
    # 12 x 10 s it could finish before the signal arrived (exit 0)
    cmd = [
        str(UAVLOC),
        "sweep",
        "thesis_orbit",
        "--seeds",
        str(N_RUNS),
        "--workers",
        "2",
        "--set",
        "duration_s=60",
        "--out",
        str(out),
        "--quiet",
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group, as a terminal's job is
        # and SIGINT not inherited as ignored (a job started with `&` by a non-interactive shell, as CI
        # may run the suite, has it ignored, and Python then never raises on it): as from a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 120
        # a finished row, and the results.csv written after it (a signal between the two is a window of
        # a few bytecodes that a real Ctrl-C almost never hits, but a poll of runs.jsonl always would)
        while not (_finished_lines(out / "runs.jsonl") and (out / "results.csv").exists()):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no run finished in 120 s"
            time.sleep(0.02)
        if to_group:
            os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the parent and the workers get it
        else:
            os.kill(proc.pid, signal.SIGINT)  # `kill -INT`: the parent alone
        t_int = time.monotonic()
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - t_int
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = err.decode()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "distributed." not in err, err
    assert err.strip().splitlines() == ["uavloc sweep: interrupted"], err
    assert took < 15, f"{took:.1f} s from Ctrl-C to exit"  # the workers are not waited for (was 4 s + kill)
    t_gone = time.monotonic()
    while _group_alive(proc.pid) and time.monotonic() - t_gone < 10:  # no worker outlives the sweep
        time.sleep(0.05)
    assert not _group_alive(proc.pid), "worker processes left running"

    kept = _finished_lines(out / "runs.jsonl")
    assert 1 <= len(kept) < N_RUNS
    recs = [json.loads(line) for line in kept]
    assert all(r["status"] == "ok" for r in recs)
    csv = pd.read_csv(out / "results.csv")  # rewritten at the interruption, from the finished runs
    assert sorted(csv["index"]) == sorted(r["index"] for r in recs)
    if not to_group:
        return

    # resuming keeps the finished lines byte for byte and runs the rest
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = _finished_lines(out / "runs.jsonl")
    assert lines[: len(kept)] == kept
    assert sorted(json.loads(x)["index"] for x in lines) == list(range(N_RUNS))


STUDY_STOPPED_BY_CALLER = """
import json, logging, signal, sys
import distributed  # sets its loggers' levels
from sim.experiments.study import thesis_study

names = ("distributed", "distributed.nanny", "distributed.client", "distributed.worker")
levels = {n: logging.getLogger(n).level for n in names}
handler = signal.getsignal(signal.SIGINT)

def stop(run):
    raise KeyboardInterrupt

res = thesis_study(2, duration_s=60, workers=2, mc_samples=2000, on_run=stop, out_dir=sys.argv[1])
print(json.dumps({"interrupted": res.interrupted, "runs": len(res.runs),
                  "levels_restored": {n: logging.getLogger(n).level for n in names} == levels,
                  "sigint_restored": signal.getsignal(signal.SIGINT) is handler}))
"""


def test_study_stopped_by_its_caller_closes_the_cluster_quietly(tmp_path):
    """Ctrl-C while the parent handles a finished run (here raised by ``on_run``), the workers not
    signalled: the cluster is closed at once all the same, the workers told to log nothing first."""
    runs = tmp_path / "runs.jsonl"
    done = subprocess.run(
        [sys.executable, "-c", STUDY_STOPPED_BY_CALLER, str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "distributed." not in done.stderr, done.stderr
    assert json.loads(done.stdout) == {"interrupted": True, "runs": 1, "levels_restored": True, "sigint_restored": True}
    assert len(runs.read_text().splitlines()) == 1
