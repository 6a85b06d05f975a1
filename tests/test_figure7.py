"""Fig. 7 (haps_planner.figures.sar_power): the base station's effect on P_Rad is shown as differences, and the
caption's numbers are the plans' own (issue 13 point 5)."""

from __future__ import annotations

import re

import numpy as np
from haps_model import build_schedule, load_params
from haps_planner import figures


def test_caption_states_the_energy_altitude_and_power_effect(tmp_path):
    params = load_params()
    moved = params.replace(link={"base_station_m": figures.MOVED_BASE_STATION_M})
    reference = build_schedule(params, [20000.0, 26173.0, 32000.0], 152)
    other = build_schedule(moved, [20000.0, 26143.0, 32000.0], 152)
    caption = figures.base_station_effect_caption(reference, other, "BS (20 km, 20 km, 0 km)")
    extra_wh = (other.p_com_w.sum() - reference.p_com_w.sum()) * 20.0 / 3600.0
    numbers = [float(v) for v in re.findall(r"[-+]?\d+\.?\d*", caption.split("needs", 1)[1])]
    assert numbers[0] == round(extra_wh, 2) and extra_wh > 0
    assert "at most 30 m" in caption
    shift = np.max(np.abs(other.p_rad_w / reference.p_rad_w - 1.0))
    assert f"P_Rad by at most {shift:.2%}" in caption and 0 < shift < 0.01
    path = figures.sar_power(("BS (0 km, 0 km, 0 km)", reference), {"moved": other}, caption, tmp_path / "f7.png")
    assert path.stat().st_size > 10_000


def test_a_different_n_is_said_not_plotted_as_a_difference(tmp_path):
    params = load_params()
    reference = build_schedule(params, [20000.0, 26173.0, 32000.0], 152)
    other = build_schedule(params, [20000.0, 26173.0, 32000.0], 150)
    caption = figures.base_station_effect_caption(reference, other, "elsewhere")
    assert "different N (150)" in caption
    assert figures.sar_power(("here", reference), {"other": other}, caption, tmp_path / "f7.png").exists()
