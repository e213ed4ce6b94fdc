"""An observation without a detection from a level UAV at 60 m, looking down: the base that the
map_registration tests give their registered fixes."""

from __future__ import annotations

import numpy as np

from localization.estimators.base import observation_from
from localization.geometry import CameraIntrinsics, MountGeometry


def base_observation():
    tel = type(
        "T",
        (),
        {
            "t_s": 0.0,
            "pos_ned_m": np.array([0.0, 0.0, -60.0]),
            "att_rad": np.zeros(3),
            "gimbal_rad": np.array([0.0, -1.5]),
            "course_rad": 0.0,
        },
    )()
    return observation_from(0.0, None, tel, CameraIntrinsics(), MountGeometry())
