"""A geolocator of the user's own, named in the scenario (docs/geolocators.md), replaces the built-in one."""

from __future__ import annotations

import numpy as np
import pytest

from sim.config.errors import UavlocInputError
from sim.config.scenario import load_scenario
from sim.loop import simulate
from sim.output.run_folder import samples_frame
from sim.world import build

SHIFTED = """
    import numpy as np
    from localization.geometry import Geolocation
    from sim.ground.geolocator import FlatGeolocator

    class Shifted(FlatGeolocator):
        '''The thesis's flat ground, every point moved offset_m north.'''

        def __init__(self, intrinsics, mount, operator, offset_m=0.0):
            super().__init__(intrinsics, mount)
            self.offset = np.array([offset_m, 0.0, 0.0])

        def locate(self, pixel_xy, tel):
            g = super().locate(pixel_xy, tel)
            return Geolocation(g.target_ned_m + self.offset, g.lam_m, g.camera_ned_m, g.unscaled_ned_m, g.status)

    class NoLocate:
        reports_down = False

        def __init__(self, intrinsics, mount, operator):
            pass
"""

STILL = ["duration_s=25"]


def test_a_plugin_geolocator_moves_every_raw_point_by_its_offset(user_plugin):
    """Each raw point of the run is the thesis's flat-ground point of its own pixel and telemetry, 5 m north."""
    from types import SimpleNamespace

    from sim.ground.geolocator import FlatGeolocator
    from sim.world import intrinsics_of, mount_of

    user_plugin("my_geolocators", SHIFTED)
    over = ["localization.geolocator=my_geolocators:Shifted", "localization.geolocator_params={offset_m: 5.0}"]
    scn = load_scenario("thesis_orbit", [*STILL, *over])
    df = samples_frame(simulate(build(scn, render=False)))
    assert len(df) > 20
    flat = FlatGeolocator(intrinsics_of(scn), mount_of(scn))
    for r in df.itertuples():
        tel = SimpleNamespace(
            pos_ned_m=np.array([r.north_m, r.east_m, -r.altitude_m]),
            att_rad=np.radians([r.roll_deg, r.pitch_deg, r.yaw_deg]),
            gimbal_rad=np.radians([r.gimbal_az_deg, r.gimbal_el_deg]),
        )
        p = flat.locate(np.array([r.pixel_x, r.pixel_y]), tel).target_ned_m[0]
        np.testing.assert_allclose([r.est_north_m, r.est_east_m], [p[0] + 5.0, p[1]], atol=1e-6)


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["localization.geolocator=my_geolocators:NoLocate"], "lacks locate, on_ground"),
        (["localization.geolocator=my_geolocators:Missing"], "has no 'Missing'"),
        (["localization.geolocator=no_such_module_xyz:G"], "cannot import module"),
        (["localization.geolocator=my_geolocators:Shifted", "localization.geolocator_params={bad: 1}"], "unexpected keyword"),
    ],
)
def test_a_geolocator_that_cannot_be_built_is_an_input_error_before_the_run(user_plugin, overrides, match):
    user_plugin("my_geolocators", SHIFTED)
    from sim.world import preflight

    scn = load_scenario("thesis_orbit", [*STILL, *overrides])
    with pytest.raises(UavlocInputError, match="localization.geolocator: .*" + match):
        preflight(scn)


def test_geolocator_keys_are_checked_at_load():
    with pytest.raises(UavlocInputError, match="localization.geolocator"):
        load_scenario("thesis_orbit", ["localization.geolocator=flat"])
    with pytest.raises(UavlocInputError, match="localization.geolocator_params"):
        load_scenario("thesis_orbit", ["localization.geolocator_params={a: 1}"])
