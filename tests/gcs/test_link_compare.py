"""The upload read-back comparison: what the mission protocol round-trips is equal, anything
else is still caught (pure; PX4's answers as :func:`gcs.sim.mission_protocol.as_stored`
reproduces them, checked against PX4 itself in tests/e2e/px4/test_px4_house.py)."""

import dataclasses
import math

import numpy as np
import pytest

from gcs import mission_items as M
from gcs.errors import VerifyMismatch
from gcs.geofence import fence_items
from gcs.sim.mission_protocol import as_stored
from gcs.upload import compare
from link_fixtures import make_plan


def _f32(v: float) -> float:
    return float(np.float32(v))


def _px4_answer(items):
    """What PX4 sends back: INT frames, fence flags, float32 params and z."""
    return [dataclasses.replace(as_stored(it), param1=_f32(it.param1), param2=_f32(it.param2),
                                param3=_f32(it.param3), param4=_f32(it.param4), z=_f32(it.z))
            for it in items]


@pytest.mark.parametrize("frame", ["relative", "amsl"])
def test_px4_answer_is_the_same_mission_and_fence(frame):
    plan = make_plan(n_views=5)
    items = M.build_items(plan, altitude_frame=frame)
    fence = fence_items(plan)
    got, got_fence = _px4_answer(items), _px4_answer(fence)
    assert {it.frame for it in got if it.command == M.NAV_WAYPOINT} == \
        {6 if frame == "relative" else 5}
    assert got_fence[0].current == 1 and {it.autocontinue for it in got_fence} == {0}
    compare(items, got, "mission")
    compare(fence, got_fence, "geofence")


CHANGES = [
    ("command", lambda it: dataclasses.replace(it, command=M.NAV_LAND)),
    ("x", lambda it: dataclasses.replace(it, x=it.x + 1)),          # 1e-7 deg ≈ 1 cm
    ("y", lambda it: dataclasses.replace(it, y=it.y - 1)),
    ("z", lambda it: dataclasses.replace(it, z=it.z + 0.05)),
    ("param2", lambda it: dataclasses.replace(it, param2=it.param2 + 0.5)),
    ("param4", lambda it: dataclasses.replace(it, param4=math.nan)),   # yaw set → free yaw
    ("autocontinue", lambda it: dataclasses.replace(it, autocontinue=0)),
    ("frame", lambda it: dataclasses.replace(it, frame=M.FRAME_GLOBAL)),   # relative → AMSL
    ("frame", lambda it: dataclasses.replace(it, frame=5)),      # relative → AMSL (INT twin)
    ("seq", lambda it: dataclasses.replace(it, seq=it.seq + 1)),
]


@pytest.mark.parametrize("field,change", CHANGES, ids=[c[0] for c in CHANGES])
def test_a_truly_different_item_is_caught_naming_the_field(field, change):
    plan = make_plan(n_views=3)
    items = M.build_items(plan)
    got = _px4_answer(items)
    k = M.capture_seqs(items)[1] - 1                    # a capture waypoint
    got[k] = change(got[k])
    with pytest.raises(VerifyMismatch, match=rf"item {k} \(command 16\) differs after upload: "
                                             rf"{field} "):
        compare(items, got, "mission")


def test_nan_params_must_stay_nan_and_fence_positions_still_count():
    plan = make_plan(n_views=3)
    items = M.build_items(plan)
    g = next(i for i, it in enumerate(items) if it.command == M.DO_GIMBAL_MANAGER_PITCHYAW)
    got = _px4_answer(items)
    got[g] = dataclasses.replace(got[g], param3=0.0)                # NaN (not set) → 0
    with pytest.raises(VerifyMismatch, match="param3 nan != 0.0"):
        compare(items, got, "mission")
    fence = fence_items(plan)
    got_f = _px4_answer(fence)
    got_f[2] = dataclasses.replace(got_f[2], y=got_f[2].y + 10)
    with pytest.raises(VerifyMismatch, match="geofence: item 2 .* y "):
        compare(fence, got_f, "geofence")
    with pytest.raises(VerifyMismatch, match="sent 4 items, the vehicle holds 3"):
        compare(fence[:4], got_f[:3], "geofence")


def test_frame_twins_are_exactly_the_int_pairs():
    assert M.same_frame(3, 6) and M.same_frame(6, 3) and M.same_frame(0, 5)
    assert M.same_frame(10, 11) and M.same_frame(2, 2)
    assert not M.same_frame(3, 0) and not M.same_frame(6, 5) and not M.same_frame(3, 11)
    assert not M.same_frame(2, 3)
