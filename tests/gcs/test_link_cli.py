"""The link commands as the operator runs them: `gcs connect / upload / fly`, errors exit 2."""

import re

import pytest
from typer.testing import CliRunner

from gcs.cli import app
from link_fixtures import Simulator, make_plan, write_plan_dir

runner = CliRunner()


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    r = runner.invoke(app, ["fly", str(tmp_path), "udpin://0.0.0.0:14540"])
    assert r.exit_code == 2 and "no plan.json here" in r.output
    r = runner.invoke(app, ["connect", "udp:/x"])
    assert r.exit_code == 2 and "unsupported connection URL" in r.output
    d = write_plan_dir(tmp_path / "p", make_plan(n_views=2))
    r = runner.invoke(app, ["upload", str(d), "udpin://0.0.0.0:14540", "--frame", "agl"])
    assert r.exit_code == 2 and "allowed: relative, amsl" in r.output
    assert not (d / "flight_log.jsonl").exists()


@pytest.mark.sim
def test_connect_upload_fly_against_the_simulator(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=4))
    with Simulator(tmp_path, plan_dir=d) as sim:
        r = runner.invoke(app, ["connect", sim.url])
        assert r.exit_code == 0 and "armable" in r.output and "FIX_3D" in r.output
        r = runner.invoke(app, ["upload", str(d), sim.url])
        assert r.exit_code == 0 and "read back identical" in " ".join(r.output.split())
        r = runner.invoke(app, ["fly", str(d), sim.url, "--no-live", "--no-prompt",
                                "--download"])
        assert r.exit_code == 0, r.output
    assert re.search(r"photos_downloaded +4\b", r.output)
    assert len(list((d / "photos").glob("IMG_*.jpg"))) == 4


@pytest.mark.sim
def test_fly_with_the_live_3d_view_follows_the_vehicle(tmp_path, monkeypatch):
    """`gcs fly --preview` feeds every monitor tick to the meshcat view: the vehicle marker
    moves, reached items and photos are drawn."""
    import gcs.preview as P
    seen = []
    real_follow = P.LivePreview.follow

    def spy(self, state):
        seen.append((state.current, state.captures))
        return real_follow(self, state)
    monkeypatch.setattr(P.LivePreview, "follow", spy)
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=3))
    with Simulator(tmp_path, plan_dir=d) as sim:
        r = runner.invoke(app, ["fly", str(d), sim.url, "--no-live", "--no-prompt", "--preview"])
    assert r.exit_code == 0, r.output
    assert "3D view: http" in r.output
    assert len(seen) > 5 and seen[-1][1] == 3            # ticks seen, all three photos counted
