"""The run-history file: one record per training invocation in ``invocations.json``; a run recorded in
``sessions.json`` (the file's earlier name) is still read and reported, and its next invocation carries
the records over; a file that is not a list of records is kept as ``<name>.unreadable-<time>.json``."""

from __future__ import annotations

import json
import logging

from report_helpers import finished_run

from learning.reports.report import write_report
from learning.runs import provenance


def _record(wall_s: float = 60.0) -> dict:
    return {
        "started": "2026-01-01T10:00:00",
        "started_unix": 1_767_261_600.0,
        "ended": "2026-01-01T10:01:00",
        "wall_s": wall_s,
        "interrupted": False,
        "machine": {"system": "Linux", "arch": "x86_64", "cpu": "Old CPU", "cores": 4, "python": "3.11.0"},
        "versions": {"fvrs": "0.0.9"},
    }


def test_an_invocation_is_recorded_in_invocations_json(tmp_path):
    with provenance.recorded_invocation(tmp_path) as index:
        assert index == 0
    assert (tmp_path / provenance.INVOCATIONS).is_file() and provenance.INVOCATIONS == "invocations.json"
    assert not (tmp_path / "sessions.json").exists()
    (record,) = json.loads((tmp_path / "invocations.json").read_text())
    assert record["ended"] is not None and record["wall_s"] >= 0 and record["interrupted"] is False
    assert provenance.invocations_note([record]) == "over 1 invocation(s)"
    assert provenance.has_invocation_records(tmp_path)


def test_an_old_run_with_sessions_json_is_read_and_reported(tmp_path):
    run = finished_run(tmp_path / "run", {"fv": [20, 40]})
    (run / "sessions.json").write_text(json.dumps([_record(60.0), _record(30.0)]))
    assert provenance.has_invocation_records(run)
    assert [r["wall_s"] for r in provenance.read_invocations(run)] == [60.0, 30.0]
    write_report(run)
    md = (run / "report.md").read_text()
    assert "Wall time 90 s over 2 invocation(s);" in md and "Old CPU, 4 cores" in md
    assert "session" not in md.lower()
    assert json.loads((run / "summary.json").read_text())["wall_s"] == 90.0
    assert not (run / "invocations.json").exists()  # a report changes no record


def test_the_next_invocation_of_an_old_run_carries_its_records_into_invocations_json(tmp_path, caplog):
    (tmp_path / "sessions.json").write_text(json.dumps([_record(60.0)]))
    with caplog.at_level(logging.INFO, logger="learning.runs.provenance"):
        with provenance.recorded_invocation(tmp_path) as index:
            assert index == 1
    assert not (tmp_path / "sessions.json").exists()
    records = json.loads((tmp_path / "invocations.json").read_text())
    assert len(records) == 2 and records[0] == _record(60.0) and records[1]["wall_s"] is not None
    assert "its 1 invocation record(s) go on in invocations.json" in caplog.text


def test_invocations_json_is_read_before_a_stale_sessions_json(tmp_path):
    (tmp_path / "sessions.json").write_text(json.dumps([_record(60.0)]))
    (tmp_path / "invocations.json").write_text(json.dumps([_record(5.0)]))
    assert [r["wall_s"] for r in provenance.read_invocations(tmp_path)] == [5.0]
    provenance.end_invocation(tmp_path, provenance.start_invocation(tmp_path))
    assert len(provenance.read_invocations(tmp_path)) == 2
    assert json.loads((tmp_path / "sessions.json").read_text()) == [_record(60.0)]  # left as it was


def test_a_garbage_history_file_is_kept_under_its_own_name(tmp_path, caplog):
    for name in ("sessions", "invocations"):
        run = tmp_path / name
        run.mkdir()
        (run / f"{name}.json").write_text("{garbage")
        assert provenance.read_invocations(run) == []
        with caplog.at_level(logging.WARNING, logger="learning.runs.provenance"):
            provenance.end_invocation(run, provenance.start_invocation(run))
        (kept,) = run.glob(f"{name}.unreadable-*.json")
        assert kept.read_text() == "{garbage"
        assert f"not a list of well-formed invocation records; kept as {kept.name}" in caplog.text
        assert len(provenance.read_invocations(run)) == 1
        assert sorted(p.name for p in run.iterdir()) == sorted(["invocations.json", kept.name])


def test_no_record_is_no_history(tmp_path):
    assert provenance.read_invocations(tmp_path) == [] and not provenance.has_invocation_records(tmp_path)
    run = finished_run(tmp_path / "run", {"fv": [20, None]})
    write_report(run)
    assert "(no invocation records in this run)" in (run / "report.md").read_text()
