"""A campaign directory remembers the code that computed its rows (codestamp.py): a resume
after a code change is refused in one line, a directory from before stamps is resumed with
a note."""
from __future__ import annotations

import json

import pytest

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_sim.campaign import codestamp, run, scorecard
from auv_dive_sim.campaign.scorecard import Plan, parse_controllers
from auv_dive_sim.campaign.spec import SweepSpec


def _tree(tmp_path, text):
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True, exist_ok=True)
    (root / "a.py").write_text("x = 1\n")
    (root / "sub" / "gains.json").write_text(text)
    (root / "notes.txt").write_text("not code")
    return {"pkg": str(root)}


def test_stamp_follows_code_and_data_files_only(tmp_path):
    roots = _tree(tmp_path, "[1]")
    s0 = codestamp.code_stamp(roots)
    assert len(s0) == 16 and codestamp.code_stamp(roots) == s0
    (tmp_path / "pkg" / "notes.txt").write_text("edited")
    assert codestamp.code_stamp(roots) == s0                 # not a .py or .json file
    (tmp_path / "pkg" / "sub" / "gains.json").write_text("[2]")
    assert codestamp.code_stamp(roots) != s0                 # a stored gain is code here
    # the running code's stamp covers the four project packages
    assert codestamp.current() == codestamp.code_stamp(
        {p: str(__import__(p).__path__[0]) for p in codestamp.PACKAGES})


def _stamp_file(path, code):
    meta = json.loads(path.read_text())
    if code is None:
        meta.pop("code")
    else:
        meta["code"] = code
    path.write_text(json.dumps(meta))


@pytest.mark.parametrize("kind", ["sweep", "scorecard"])
def test_resume_by_other_code_is_refused_and_a_legacy_dir_noted(tmp_path, capsys, kind):
    out = str(tmp_path / kind)
    if kind == "sweep":
        spec = SweepSpec(seeds=[0, 1])

        def prepare():
            run.prepare_dir(out, spec, record=False)
        meta = tmp_path / kind / "sweep.json"
    else:
        plan = Plan(parse_controllers("pid"), [0])

        def prepare():
            scorecard._prepare(out, plan)
        meta = tmp_path / kind / "scorecard.json"
    prepare()
    assert json.loads(meta.read_text())["code"] == codestamp.current()
    prepare()                                                 # same code: resumes, no note
    assert capsys.readouterr().err == ""
    _stamp_file(meta, "0123456789abcdef")
    with pytest.raises(BadInput, match=f"holds a {kind} of other code .*use a new --out"):
        prepare()
    _stamp_file(meta, None)
    prepare()
    assert "has no code stamp" in capsys.readouterr().err
