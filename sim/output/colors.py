"""One colour per estimator, the same in the plots, the report and the recording.

The thesis's four filters keep the colours they always had (matplotlib's tab10 blue, orange,
green, purple); every other estimator, built in or a plug-in, takes the next free colour in the
order of the run's estimator list. Red is the truth's and grey the raw samples', so no estimator
gets either; past the list's twelve colours, hues are spread by the golden angle (still no red).
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence

RGB = tuple[int, int, int]

THESIS: dict[str, RGB] = {"true_average": (31, 119, 180), "moving_average": (255, 127, 14), "rls": (44, 160, 44), "kalman": (148, 103, 189)}
# the others, in order: tab10's remaining non-red, non-grey colours, then a few darker distinct ones
MORE: tuple[RGB, ...] = (
    (23, 190, 207),
    (188, 189, 34),
    (227, 119, 194),
    (140, 86, 75),
    (0, 0, 128),
    (0, 128, 0),
    (128, 128, 0),
    (255, 0, 255),
)


def _extra(k: int) -> RGB:
    """The k-th colour beyond MORE: golden-angle hues away from red (hue 0.1-0.9), full saturation."""
    h = 0.1 + ((k * 0.618033988749895) % 1.0) * 0.8
    r, g, b = colorsys.hsv_to_rgb(h, 0.85, 0.8)
    return int(r * 255), int(g * 255), int(b * 255)


def estimator_colors(names: Sequence[str]) -> dict[str, RGB]:
    """name -> (r, g, b) 0-255 for the run's estimators ``names`` (in the run's order): all different."""
    out: dict[str, RGB] = {}
    for n in names:
        if n in THESIS:
            out[n] = THESIS[n]
    free = iter(MORE)
    k = 0
    for n in names:
        if n in out:
            continue
        c = next(free, None)
        if c is None:
            c, k = _extra(k), k + 1
        out[n] = c
    return out


def mpl(rgb: RGB) -> tuple[float, float, float]:
    """An (r, g, b) 0-255 colour as matplotlib's 0-1 floats."""
    return rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0
