"""Flight log: records, torn lines, resume points (pure file I/O)."""

import json

from gcs.flightlog import FlightLog, read_log, resume_point


def test_every_record_is_on_disk_as_soon_as_written(tmp_path):
    p = tmp_path / "log.jsonl"
    with FlightLog(p) as flog:
        flog.write("session", plan="x", url="u")
        flog.write("telemetry", lat_deg=1.0, battery_pct=float("nan"))
        # another reader sees both lines while the log is still open
        lines = p.read_text().splitlines()
        assert [json.loads(x)["kind"] for x in lines] == ["session", "telemetry"]
        assert json.loads(lines[1])["battery_pct"] is None      # NaN is not JSON
    assert all("t" in r for r in read_log(p))


def test_torn_last_line_is_skipped(tmp_path):
    p = tmp_path / "log.jsonl"
    with FlightLog(p) as flog:
        flog.write("session")
        flog.write("item", sortie=0, seq=3)
    with open(p, "a") as f:
        f.write('{"t": 1, "kind": "ite')
    assert [r["kind"] for r in read_log(p)] == ["session", "item"]


def _log(tmp_path, records):
    p = tmp_path / "log.jsonl"
    with FlightLog(p) as flog:
        for kind, fields in records:
            flog.write(kind, **fields)
    return read_log(p)


def test_resume_points(tmp_path):
    base = [("session", {"resume": None}), ("sortie_start", {"sortie": 0}),
            ("item", {"sortie": 0, "seq": 0}), ("item", {"sortie": 0, "seq": 1})]
    # GCS stopped mid-sortie: continue after the last reached item
    assert resume_point(_log(tmp_path / "a", base)) == (0, 2)
    # battery RTL: interrupted sortie
    r = base + [("sortie_end", {"sortie": 0, "interrupted": True})]
    assert resume_point(_log(tmp_path / "b", r)) == (0, 2)
    # a resume run reached more items of the same sortie (planned seqs), then stopped
    r2 = r + [("session", {"resume": [0, 2]}), ("sortie_start", {"sortie": 0}),
              ("item", {"sortie": 0, "seq": None}), ("item", {"sortie": 0, "seq": 7})]
    assert resume_point(_log(tmp_path / "c", r2)) == (0, 8)
    # sortie 0 finished, sortie 1 not started
    r3 = base + [("sortie_end", {"sortie": 0, "interrupted": False})]
    assert resume_point(_log(tmp_path / "d", r3)) == (1, 0)
    # a complete run: nothing to resume; a fresh run restarts the count
    r4 = r3 + [("summary", {"complete": True})]
    assert resume_point(_log(tmp_path / "e", r4)) is None
    r5 = r4 + [("session", {"resume": None}), ("sortie_start", {"sortie": 0})]
    assert resume_point(_log(tmp_path / "f", r5)) == (0, 0)
