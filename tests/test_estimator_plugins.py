"""Plug-in estimators: the contract, every built-in conforms, and a user's estimator from a file
outside the repository runs from a scenario and shows in the outputs (docs/estimators.md)."""

from __future__ import annotations

import inspect
import json
import textwrap

import numpy as np
import pandas as pd
import pytest

from localization.estimators import base
from localization.estimators.base import Estimator, make_estimator, observation_from
from localization.estimators.template import MedianEstimator
from localization.geometry import CameraIntrinsics, MountGeometry, look_at_gimbal, project
from sim.cli import main as cli_main
from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario


class _Tel:
    def __init__(self, t_s, pos, att, gim):
        self.t_s, self.pos_ned_m, self.att_rad, self.gimbal_rad, self.course_rad = t_s, pos, att, gim, att[2]


def _orbit_observations(n=60, target=(80.0, 60.0, 0.0), radius_m=50.0, alt_m=60.0):
    """Exact observations of a target from a circular orbit (gimbal on the target)."""
    intr, mount = CameraIntrinsics(), MountGeometry()
    target = np.asarray(target, float)
    out = []
    for k in range(n):
        a = 2 * np.pi * k / n
        pos = target + np.array([radius_m * np.cos(a), radius_m * np.sin(a), -alt_m - target[2]])
        att = np.array([np.radians(18.0), np.radians(3.0), a + np.pi / 2])
        gim = look_at_gimbal(target, pos, att, mount)[0]
        px = project(target, pos, att, gim, intr, mount).pixel_xy[0]
        out.append(observation_from(0.2 * k, px, _Tel(0.2 * k, pos, att, gim), intr, mount))
    return out


@pytest.mark.parametrize("kind", base.builtin_kinds() + ["localization.estimators.template:MedianEstimator"])
def test_every_estimator_kind_honours_the_contract(kind):
    est = make_estimator(kind, {"window": 30} if kind == "moving_average" else {})
    assert isinstance(est, Estimator)
    assert est.estimate(0.0) is None  # nothing before data
    obs = _orbit_observations()
    if kind == "map_registration":  # its input is the frame's registered fix (here: the exact point)
        import dataclasses

        obs = [dataclasses.replace(o, registered_ne_m=o.ground_ned_m[:2], registered_cov_m2=np.eye(2)) for o in obs]
    miss = observation_from(0.0, None, obs[0].telemetry, obs[0].intrinsics, obs[0].mount)
    est.update(miss)  # a frame without a detection changes nothing
    assert est.estimate(0.0) is None
    for o in obs:
        est.update(o)
    e = est.estimate(obs[-1].t_s)
    assert e is not None and np.shape(e) == (3,) and np.all(np.isfinite(e))
    # exact observations of a flat-ground target: every estimator lands on it (orbit-long windows)
    assert np.hypot(*(np.asarray(e)[:2] - [80.0, 60.0])) < 0.5, (kind, e)
    if base.has_covariance(est):
        c = est.covariance(obs[-1].t_s)
        assert c is None or (np.shape(c) in ((2, 2), (3, 3)) and np.allclose(c, np.transpose(c)))
    est.reset()
    assert est.estimate(obs[-1].t_s) is None


def test_thesis_filters_behind_the_adapter_equal_the_filters_themselves():
    from localization.estimators.filters import make_filter

    obs = _orbit_observations(40)
    for name in ("true_average", "rls", "kalman"):
        est, raw = make_estimator(name), make_filter(name)
        for o in obs:
            est.update(o)
            raw.update(o.ground_ned_m[:2], t_s=o.t_s)
        np.testing.assert_array_equal(est.estimate(1.0)[:2], raw.estimate)


def test_unknown_kind_and_bad_params_are_clear_input_errors(tmp_path):
    with pytest.raises(ValueError, match="built-in kinds: .*true_average"):
        make_estimator("true_averge")
    with pytest.raises(ValueError, match="cannot import module 'no_such_mod'.*PYTHONPATH"):
        make_estimator("no_such_mod:Thing")
    with pytest.raises(ValueError, match="it takes: .*x0"):
        make_estimator("kalman", {"x00": [0, 0]})
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: thesis_orbit\nestimators:\n  - {name: k, kind: kalman, params: {q_m2: 1}}\n")
    with pytest.raises(UavlocInputError, match=r"estimators\.0.*it takes"):
        load_scenario(bad)
    bad.write_text("base: thesis_orbit\nmission: {center_estimator: kalman2}\n")
    with pytest.raises(
        UavlocInputError,
        match=r"key 'mission.center_estimator': 'kalman2' is not the name of an "
        r"estimators entry; did you mean 'kalman'\?",
    ):
        load_scenario(bad)
    bad.write_text("base: thesis_orbit\nfilters: {enabled: [kalman]}\n")
    with pytest.raises(UavlocInputError, match="now 'estimators'"):
        load_scenario(bad)


def test_template_is_a_documented_starting_point():
    src = inspect.getsource(MedianEstimator)
    for method in ("def update", "def estimate", "def reset", "def covariance"):
        assert method in src


USER_MODULE = '''
import numpy as np

class LastPoint:
    """The newest used ground point, nothing more (a user's toy estimator)."""

    def __init__(self, lag: int = 0):
        self.lag = lag
        self.reset()

    def update(self, obs):
        if obs.used and obs.ground_ned_m is not None:
            self.points.append(obs.ground_ned_m)

    def estimate(self, t_s):
        return None if len(self.points) <= self.lag else np.asarray(self.points[-1 - self.lag])

    def reset(self):
        self.points = []
'''


def test_a_user_estimator_from_outside_the_repo_runs_from_a_scenario(tmp_path, user_plugin):
    user_plugin("my_estimators", USER_MODULE)  # outside the repository, as PYTHONPATH=elsewhere would
    scn = tmp_path / "mine.yaml"
    scn.write_text(
        textwrap.dedent("""\
        base: thesis_orbit
        name: mine
        estimators:
          - {name: true_average, kind: true_average}
          - {name: last, kind: "my_estimators:LastPoint", params: {lag: 1}}
          - {name: median, kind: "localization.estimators.template:MedianEstimator"}
        mission: {center_estimator: median}
        """)
    )
    out = tmp_path / "run"
    assert cli_main(["run", str(scn), "--no-render", "--duration", "40", "--out", str(out), "--quiet", "--no-plots", "--no-recording"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert list(m["estimators"]) == ["true_average", "last", "median"]
    df = pd.read_csv(out / "samples.csv")
    used = df[df.used.astype(bool)]
    # LastPoint with lag 1 is, row by row, the previous used raw estimate
    np.testing.assert_allclose(used.last_north_m.to_numpy()[2:], used.est_north_m.to_numpy()[1:-1], atol=2e-6)
    assert m["estimators"]["median"]["final_error_m"] < 15.0
