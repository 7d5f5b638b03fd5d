"""The live terminal view renders the state the operator needs."""

import time

from rich.console import Console

from gcs import mission_items as M
from gcs.monitor import FlightState, render_view
from link_fixtures import make_plan


def _text(state) -> str:
    c = Console(record=True, width=100)
    c.print(render_view(state))
    return c.export_text()


def test_view_shows_progress_position_battery_mode_and_link():
    items = M.build_items(make_plan(n_views=4))
    s = FlightState(sortie=1, sorties=3, items=items, total=len(items), current=5, reached=5,
                    captures=1, captures_total=4, lat_deg=47.1234567, lon_deg=8.7654321,
                    alt_m=500.0, rel_alt_m=12.0, ground_speed_m_s=3.2, battery_pct=76.0,
                    mode="MISSION", armed=True, in_air=True)
    out = _text(s)
    for needle in ("2/3", f"5/{len(items)}", "1/4", "47.1234567", "8.7654321", "12.0 m rel",
                   "3.2 m/s", "76 %", "MISSION", "up", "p pause"):
        assert needle in out, needle
    s.link_up = False
    s.last_heard = time.time() - 7
    assert "LOST 7 s" in _text(s)
