"""Pre-flight: the battery a sortie needs counts the level at which PX4 ends it (issue 25)."""

import pytest

from gcs.session import battery_needed_pct


def test_battery_needed_counts_the_vehicles_own_failsafe_level():
    # PX4 returns by itself at 20 % (BAT_CRIT_THR with COM_LOW_BAT_ACT 3): a sortie of a
    # quarter of the usable time needs 20 + 80 * 0.25 * 1.1 = 42 %, not 27.5 %
    assert battery_needed_pct(20.0, 300.0, 1200.0) == pytest.approx(42.0)
    assert battery_needed_pct(0.0, 300.0, 1200.0) == pytest.approx(27.5)
    assert battery_needed_pct(20.0, 1200.0, 1200.0) == 100.0
