"""A graph run whose recorder closed a bag that is not whole: the bag and its metrics are kept,
metrics.json says so, and `auv-dive launch` exits 1 with the recorder's line (never 0)."""
from __future__ import annotations

import json
import os
import shutil

from auv_dive_sim.graph.launcher import RECORDER_INCOMPLETE, recorder_problem

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOLDEN = os.path.join(REPO, "tests", "data", "golden", "case1_default")
LINE = "recorder: run complete but messages missing: /auv/state_estimate 1761/2000"


def test_recorder_problem_is_its_last_line_but_the_count(tmp_path):
    log = tmp_path / "recorder.log"
    log.write_text(f"[INFO] started\n{LINE}\nrecorder: 12000 messages in /x/bag\n")
    assert recorder_problem(str(log)) == LINE
    (tmp_path / "empty.log").write_text("")
    assert f"exit {RECORDER_INCOMPLETE}" in recorder_problem(str(tmp_path / "empty.log"))


def test_launch_keeps_an_incomplete_bag_and_exits_1(tmp_path, monkeypatch, capsys):
    from auv_dive_sim import cli
    from auv_dive_sim.graph import launcher

    def fake_run_graph(sc, out, **kw):   # what run_graph returns after a recorder exit 1
        bag = os.path.join(out, "bag")
        shutil.copytree(GOLDEN, bag)
        return {"bag": bag, "recording_problem": LINE, "wall_s": 1.0, "topics": {}, "faults": ""}

    monkeypatch.setattr(launcher, "run_graph", fake_run_graph)
    monkeypatch.setattr(cli, "_claim_domain", lambda args: None)
    out = tmp_path / "run"
    rc = cli.main(["launch", "--case", "1", "--duration", "3", "--out", str(out), "--no-figures", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and LINE in err and str(out) in err and "internal error" not in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["recording"] == {"complete": False, "problem": LINE}
    assert os.path.isfile(out / "bag" / "metadata.yaml")
