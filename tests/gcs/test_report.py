"""gcs.report: label-under-path lengths (hand-solved), metrics, the HTML/PNG files, robustness to
missing optional keys, and the CLI commands' exit codes."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner
from view_fixtures import make_plan_dir

from gcs import report as R
from gcs.report import figures as RF
from gcs.report import metrics as RM
from gcs.preview import PATH_RGB
from planning import labels as L
from planning.errors import InputError


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory) -> Path:
    return make_plan_dir(tmp_path_factory.mktemp("plan"))


@pytest.fixture(scope="module")
def runner_app():
    from gcs.cli import app  # the real `gcs` command, with gcs.cli.view registered

    return CliRunner(), app


def _grid(labels_of_x):
    g = np.arange(-20.0, 20.01, 0.5)
    xx, yy = np.meshgrid(g, g)
    pts = np.c_[xx.ravel(), yy.ravel(), np.zeros(xx.size)]
    return pts, labels_of_x(pts[:, 0]).astype(np.uint8)


def test_traversed_lengths_hand_solved():
    pts, lab = _grid(lambda x: np.where(x < 0, L.STREET, L.LOW_VEGETATION))
    # A car 2 m high at 4 < x < 6 stands on the lawn: seen from above, the car wins.
    car = (pts[:, 0] > 4) & (pts[:, 0] < 6)
    pts[car, 2], lab[car] = 2.0, L.CAR
    path = np.array([[-10.0, 0, 5], [10.0, 0, 5], [10.0, 0, 15], [30.0, 0, 15]])
    got = RM.traversed_label_lengths(path, pts, lab)
    # The planner's accounting (HeightField.label_lengths): 3D metres over each label's area
    # grown by the restricted margin (1.5 m, reaching up to one 0.5 m cell farther).
    assert got[L.STREET] == pytest.approx(12.0, abs=0.3)          # x -10 .. 0, + 2 m
    assert got[L.CAR] == pytest.approx(5.5, abs=0.3)              # x 4.5 .. 6 cells, + margin
    # The lawn (also under the car) from x = -2 to the proxy's end at x = 20: the level legs
    # and the whole 10 m vertical climb at x = 10.
    assert got[L.LOW_VEGETATION] == pytest.approx(12.0 + 10.0 + 10.0, abs=0.3)
    assert got[RM.NO_LABEL] == pytest.approx(10.0, abs=0.3)      # beyond x = 20: no proxy


def test_warnings_flag_prohibited_viewpoints_and_exceeded_limits(plan_dir):
    plan = json.loads((plan_dir / "plan.json").read_text())
    assert R.warnings(plan) == []
    plan["metrics"]["prohibited_viewpoints"] = 2
    plan["metrics"]["restricted_length_m"]["street"] = 75.0
    w = R.warnings(plan)
    assert any("2 viewpoint(s) in prohibited airspace" in x for x in w)
    assert any("75.0 m flown above street, over its limit of 60.0 m" in x for x in w)
    rows = dict(R.metrics_rows(plan))
    assert rows["flown above street"] == "75.0 m (limit 60.0 m)"
    assert rows["prohibited viewpoints"] == "2"


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_report_files_are_self_contained_and_show_the_plan(plan_dir, runner_app):
    runner, app = runner_app
    res = runner.invoke(app, ["report", str(plan_dir)])
    assert res.exit_code == 0, res.output
    html_path, png_path = plan_dir / "report.html", plan_dir / "report.png"
    text = html_path.read_text()
    p = _Collect()
    p.feed(text)
    ids = {a.get("id") for _, a in p.tags}
    assert {"metrics", "baselines", "map", "certainty", "ground_labels", "segments", "angles",
            "distances", "gsd"} <= ids
    assert all(a["src"].startswith("data:image/png;base64,") for t, a in p.tags if t == "img")
    assert not [a for t, a in p.tags if t in ("script", "link")]
    # Nothing is loaded from elsewhere: every src/href is inline data or a fragment.
    refs = [v for _, a in p.tags for k, v in a.items() if k in ("src", "href", "xlink:href")]
    assert refs and all(v.startswith(("data:", "#")) for v in refs), refs
    assert "url(http" not in text and "@import" not in text
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", text))
    assert all(u.startswith("http://www.w3.org/") for u in urls), urls    # XML namespaces
    plan = json.loads((plan_dir / "plan.json").read_text())
    assert f"{plan['metrics']['path_length_m']:.1f} m" in text
    for name in plan["metrics"]["baselines"]:
        assert f"<th>{name}</th>" in text
    img = np.asarray(Image.open(png_path).convert("RGB")).astype(int)
    assert img.shape[0] > 800 and img.shape[1] > 1200
    magenta = (np.abs(img - np.array(PATH_RGB)).max(axis=2) < 30).sum()
    assert magenta > 300                                       # the path on the map


def test_report_copes_without_baselines_or_arrays(tmp_path):
    d = make_plan_dir(tmp_path / "nob", baselines=False)
    (d / "plan_data.npz").unlink()
    html_path, png_path = R.write_report(d)
    text = html_path.read_text()
    assert "<th>nbv</th>" not in text and "no surface data" in text
    assert "no proxy in plan_data.npz" in text and "<th>global (this plan)</th>" in text
    assert Image.open(png_path).size[0] > 0


def test_report_rejects_a_bad_plan_dir_and_writes_nothing(tmp_path, runner_app):
    d = make_plan_dir(tmp_path / "bad")
    (d / "plan.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="top level is not an object"):
        R.write_report(d)
    assert not (d / "report.html").exists() and not (d / "report.png").exists()
    runner, app = runner_app
    res = runner.invoke(app, ["report", str(d)])
    assert res.exit_code == 2
    assert "plan.json: top level is not an object" in res.output


def test_cli_static_and_live_preview(plan_dir, runner_app):
    runner, app = runner_app
    res = runner.invoke(app, ["preview", str(plan_dir), "--static"])
    assert res.exit_code == 0, res.output
    assert (plan_dir / "preview.html").stat().st_size > 500_000
    res = runner.invoke(app, ["preview", str(plan_dir), "--seconds", "0.5"])
    assert res.exit_code == 0 and "http://127.0.0.1:" in res.output


def test_report_compares_plans_side_by_side(tmp_path, runner_app):
    from dataclasses import replace

    from planning.geodesy import LocalFrame
    from planning.plan_file import PlanDir, read_plan_dir

    a = make_plan_dir(tmp_path / "ours")
    b = make_plan_dir(tmp_path / "theirs", baselines=False, n_views=7, seed=3)
    runner, app = runner_app
    res = runner.invoke(app, ["report", str(a), "--compare", str(b)])
    assert res.exit_code == 0, res.output
    p = _Collect()
    text = (a / "report.html").read_text()
    p.feed(text)
    assert "comparison" in {at.get("id") for _, at in p.tags}
    rows = R.comparison_rows([read_plan_dir(a), read_plan_dir(b)])
    assert [r[0] for r in rows[1:]] == ["ours (global)", "theirs (global)"]
    assert rows[2][2] == "7"                                   # images of the compared plan
    img = np.asarray(Image.open(a / "report.png").convert("RGB")).astype(int)
    purple = np.array([148, 103, 189])                         # COMPARE_COLORS[0]
    assert (np.abs(img - purple).max(axis=2) < 20).sum() > 300  # its path, curve and bars

    # A plan in another frame is drawn where it really is.
    pa = read_plan_dir(a)
    f = pa.plan.frame
    moved = replace(pa.plan, frame=LocalFrame.from_origin(f.origin_lat_deg + 1e-4,
                                                          f.origin_lon_deg, f.origin_alt_m))
    other = PlanDir(pa.path, moved, {"path_enu": np.zeros((2, 3))})
    got = RF._in_frame_of(pa, other)
    want = f.to_enu(f.origin_lat_deg + 1e-4, f.origin_lon_deg, f.origin_alt_m)
    np.testing.assert_allclose(got, np.repeat(want, 2, axis=0), atol=1e-6)
    assert got[0, 1] == pytest.approx(11.1, abs=0.1)           # 1e-4 deg of latitude north
