"""A property test over plug-in estimator behaviours (issue #23): whatever a plug-in does on each call
(a good estimate, None, NaN, a wrong shape, raising, sys.exit), the run either ends with that estimator
flagged (no final error, or the run failed naming it) or with a clear error; it never ends with a
finite final error the estimator did not produce."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.cli import main

PLUGIN = '''
import json
import math
import os
import sys

import numpy as np

class Scripted:
    """estimate() #k does script[k % len(script)]: good, none, nan, shape, raise, exit; the script is
    read when the estimator is built (the module is imported once for every example)."""

    def __init__(self):
        self.k, self.last = 0, None
        self.script = json.loads(os.environ["UAVLOC_TEST_SCRIPT"])

    def reset(self):
        self.k = 0

    def update(self, obs):
        if obs.ground_ned_m is not None:
            self.last = np.asarray(obs.ground_ned_m, float)[:2]

    def estimate(self, t_s):
        what = self.script[self.k % len(self.script)]
        self.k += 1
        if what == "good" or self.last is None:
            return None if self.last is None else self.last
        if what == "none":
            return None
        if what == "nan":
            return np.array([math.nan, math.nan])
        if what == "shape":
            return np.zeros(4)
        if what == "raise":
            raise ArithmeticError("plug-in bug")
        sys.exit(0)
'''

ACTIONS = st.sampled_from(["good", "none", "nan", "shape", "raise", "exit"])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(script=st.lists(ACTIONS, min_size=1, max_size=4))
def test_a_plugin_never_ends_with_a_finite_error_it_did_not_produce(tmp_path_factory, monkeypatch, user_plugin, script):
    user_plugin("scripted_plugin", PLUGIN)  # the script is read per run from the environment, below
    d = tmp_path_factory.mktemp("p")
    monkeypatch.setenv("UAVLOC_TEST_SCRIPT", json.dumps(script))
    out = d / "run"
    code = main(
        [
            "run",
            "thesis_orbit",
            "--no-render",
            "--duration",
            "8",
            "--out",
            str(out),
            "--quiet",
            "--no-recording",
            "--no-plots",
            "--set",
            "estimators=[{name: true_average, kind: true_average}, {name: p, kind: 'scripted_plugin:Scripted'}]",
        ]
    )
    assert code in (0, 1)  # a result, or a failed run (never exit 0 from sys.exit, never an internal error)
    m = json.loads((out / "metrics.json").read_text())
    final = m["estimators"]["p"]["final_error_m"]
    if code == 1:
        assert m["termination"].startswith("error") and (out / "error.log").is_file()
        assert "'p'" in m["termination"] or "plug-in bug" in m["termination"]  # the estimator is named
    elif final is not None:
        # a finite final error: the last call must have been one that produced an estimate
        import pandas as pd

        last = pd.read_csv(out / "samples.csv").iloc[-1]
        assert np.isfinite(last["p_north_m"]) and abs(last["p_err_m"] - final) < 1e-6
