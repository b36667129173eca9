"""The ``btfstudio session`` commands and the kill -9 test of ``session run`` (issue 16)."""
from __future__ import annotations

import csv
import json

import pytest

from btfstudio.cli import main

DESIGN = {"name": "cli", "protocol": "2afc-reference", "trials": 18, "catch": 2, "practice": 1, "seed": 2,
          "materials": [{"id": "leather", "preset": "leather", "size": 24, "sources": [
              {"id": "original"}, {"id": "blur", "kind": "distorted", "distortion": "blur", "strength": 1.2},
              {"id": "noise", "kind": "distorted", "distortion": "noise", "strength": 0.5}]}],
          "scenes": [{"id": "s0", "view": [30, 0], "light": [45, 90]}]}
OBS = {"seed": 3, "true_jod": {"original": 0, "blur": -1.5, "noise": -0.7}, "thurstone": 8, "random": 1}


def _last_json(capsys):
    out = capsys.readouterr().out.strip().splitlines()
    return json.loads(out[-1])


def test_session_commands(tmp_path, capsys):
    (tmp_path / "d.json").write_text(json.dumps(DESIGN))
    (tmp_path / "o.json").write_text(json.dumps(OBS))
    s = str(tmp_path / "s.sqlite")
    assert main(["session", "new", str(tmp_path / "d.json"), "--out", s, "--json"]) == 0
    info = _last_json(capsys)
    assert info["stimuli"] == 4 and info["renderer"] == "sample"
    assert main(["session", "new", str(tmp_path / "d.json"), "--out", s]) == 2          # no overwrite
    assert "existing file" in capsys.readouterr().err
    assert main(["session", "analyse", s]) == 2                                            # nothing answered
    assert "no answers" in capsys.readouterr().err
    assert main(["session", "run", s, "--simulate", str(tmp_path / "o.json"), "--json"]) == 0
    assert _last_json(capsys)["responses"] == 9 * 21
    assert main(["session", "analyse", s, "--report", str(tmp_path / "rep"), "--bootstrap", "100", "--json"]) == 0
    a = _last_json(capsys)
    c = {x["source"]: x for x in a["groups"][0]["conditions"]}
    assert c["blur"]["jod"] < c["noise"]["jod"] < 0 and "sim-random01" in a["flagged"]
    for f in ("index.html", "analysis.json", "conditions.csv", "responses.csv", "observers.svg"):
        assert (tmp_path / "rep" / f).exists()
    assert "<svg" in next((tmp_path / "rep").glob("jod-*.svg")).read_text()
    assert main(["session", "export", s, "--csv"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    assert len(rows) == 9 * 21 and float(rows[0]["rt_ms"]) > 0 and rows[0]["observer_kind"] == "simulated"
    assert main(["session", "info", s, "--json"]) == 0
    assert _last_json(capsys)["responses"] == 9 * 21
    (tmp_path / "bad.json").write_text(json.dumps({"true_jod": {"original": 0}, "thurstone": 2}))
    assert main(["session", "run", s, "--simulate", str(tmp_path / "bad.json")]) == 2
    assert "true_jod" in capsys.readouterr().err


@pytest.mark.slow
def test_kill9_of_session_run_loses_nothing_and_resumes(tmp_path):
    """SIGKILL `session run --simulate` at 10 seeded moments while it answers: every answered trial is
    stored exactly once, each restart begins at the first unanswered trial, and the answers equal those
    of an uninterrupted run."""
    from btfstudio.benches.sessions import kill_run
    r = kill_run(tmp_path, kills=10, seed=0)
    assert r["kills"] == 10
    assert r["kill_lost"] == 0 and r["kill_duplicates"] == 0
    assert r["kill_resume_mismatches"] == 0 and r["kill_answer_mismatches"] == 0 and r["kill_missing"] == 0
    runs = r["kill_runs"]
    assert all(x["killed"] for x in runs[:10]) and sum(x["stored"] for x in runs[:10]) >= 10
    # a kill between a commit and its report line leaves that answer unreported (stored, not lost)
    assert sum(x["stored"] for x in runs) <= r["kill_trials"]
    assert any(x["resumed_at"] for x in runs[1:])
