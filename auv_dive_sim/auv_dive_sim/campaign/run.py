"""A sweep in a directory: plan the runs, resume, dispatch to an engine, write the results.

DIR layout::

    sweep.json      the spec (vary, seeds, set), its fingerprint and the code stamp
                    (codestamp.py): a resume must match both
    .sweep.lock     the running sweep's pid, under an flock (campaign.lock): one sweep at a time
    rows/<id>.json  one finished run each, written atomically as it finishes (the source of truth)
    results.csv     every row, by id (rewritten at the end, also after Ctrl-C)
    summary.md, summary.json, figures/<metric>.png
    runs/<id>/      only with record: that run's bag/ and metrics.json (as `simulate --out`)
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.scenario.scenario import Scenario

from . import codestamp, engines, stats
from .lock import SweepLock
from .spec import MAX_RUNS, SweepSpec
from .table import Table, metric_columns


def _write_json(path: str, obj) -> None:
    """Atomically, and durably (fsync) so a kill keeps finished rows."""
    d = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=d)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1, default=repr)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _scenario_columns(kwargs: dict) -> dict:
    """Every Scenario field of a run: the validated values, or (bad scenario) the requested ones."""
    try:
        return dataclasses.asdict(Scenario(**kwargs))
    except BadInput:
        return {**dataclasses.asdict(Scenario()), **kwargs}


def make_row(result: dict, kwargs: dict) -> dict:
    scen = _scenario_columns(kwargs)
    row = {"id": result["id"], "status": result["status"], "error": result.get("error") or "",
           "wall_s": result.get("wall_s"), "cpu_s": result.get("cpu_s"), **scen}
    if result.get("metrics"):
        row.update(metric_columns(result["metrics"], scen))
    if result.get("run_dir"):
        row["run_dir"] = result["run_dir"]
    return row


def prepare_dir(out: str, spec: SweepSpec, record: bool) -> dict:
    """Create DIR or check that it holds this sweep; returns sweep.json's content."""
    meta = {**spec.to_json(), "fingerprint": spec.fingerprint(), "runs": len(spec.run_kwargs()),
            "record": bool(record), "code": codestamp.current()}
    return open_campaign_dir(out, meta, "sweep.json", "sweep", "other vary/seeds/set")


def open_campaign_dir(out: str, meta: dict, name: str, kind: str, other: str) -> dict:
    """A campaign directory (a sweep's or a scorecard's): create ``out`` with ``rows/`` and
    ``name`` holding ``meta``, or resume one whose ``name`` has the same fingerprint and code
    stamp (codestamp.py); returns the directory's meta.  BadInput (one line) otherwise;
    ``kind`` and ``other`` name the campaign and what differs in the messages."""
    out = os.path.abspath(out)
    path = os.path.join(out, name)
    if os.path.exists(out) and not os.path.isdir(out):
        raise BadInput(f"output path {out} exists and is not a directory")
    if os.path.isfile(path):
        try:
            with open(path) as f:
                old = json.load(f)
        except (OSError, ValueError) as e:
            raise BadInput(f"{path} is unreadable ({e}); use a new --out") from None
        if old.get("fingerprint") != meta["fingerprint"]:
            raise BadInput(f"{out} holds a different {kind} ({other}); use a new --out "
                           "or the same command to resume")
        note = codestamp.check_resume(out, old, meta["code"], kind)
        if note:
            print(note, file=sys.stderr)
        return old
    if os.path.isdir(out) and os.listdir(out):
        raise BadInput(f"output directory {out} exists, is not empty and holds no {name}")
    try:
        os.makedirs(os.path.join(out, "rows"), exist_ok=True)
    except OSError as e:
        raise BadInput(f"cannot create output directory {out}: {e.strerror or e}") from None
    _write_json(path, meta)
    return meta


def load_rows(out: str) -> dict:
    rows = {}
    d = os.path.join(out, "rows")
    if not os.path.isdir(d):
        return rows
    for name in sorted(os.listdir(d)):
        if name.endswith(".json") and not name.startswith("."):
            try:
                with open(os.path.join(d, name)) as f:
                    r = json.load(f)
            except (OSError, ValueError):   # a torn file cannot happen (atomic), but a hand edit can
                continue
            rows[r["id"]] = r
    return rows


def write_outputs(out: str, spec: SweepSpec, rows: dict, figures: bool = True) -> tuple:
    table = Table(list(rows.values()))
    table.to_csv(os.path.join(out, "results.csv"))
    summary = stats.summarise(table, spec.group_fields)
    if figures:
        summary["figures"] = stats.box_plots(table, summary, os.path.join(out, "figures"))
    _write_json(os.path.join(out, "summary.json"), summary)
    with open(os.path.join(out, "summary.md"), "w") as f:
        f.write(stats.summary_markdown(summary))
    return table, summary


def run_sweep(spec: SweepSpec, out: str, *, workers: int | None = None, engine: str = "local",
              ray_address: str | None = None, record: bool = False, progress=None,
              figures: bool = True) -> Table:
    """Run (or resume) the sweep `spec` into `out`; returns the Table of all its rows.

    `progress`: a progress.Progress-like object (update/close) or None. A
    KeyboardInterrupt writes results.csv and the summary of the finished rows,
    then propagates (the caller exits 130); the same call resumes.
    """
    if engine not in engines.ENGINES:
        raise BadInput(f"unknown engine {engine!r} (choose from {', '.join(engines.ENGINES)})")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise BadInput(f"--workers must be an integer >= 1, got {workers!r}")
    if spec.n_runs() > MAX_RUNS:
        raise BadInput(f"the sweep has {spec.n_runs():,} runs, more than the bound of {MAX_RUNS:,}")
    if not str(out).strip():
        raise BadInput("--out is empty: give the sweep directory")
    out = os.path.abspath(out)
    prepare_dir(out, spec, record)   # DIR exists from here on (said on Ctrl-C)
    with SweepLock(out):             # a second sweep on DIR is refused while this one runs
        return _run_locked(spec, out, workers, engine, ray_address, record, progress, figures)


def _run_locked(spec, out, workers, engine, ray_address, record, progress, figures) -> Table:
    all_kwargs = spec.run_kwargs()
    width = max(5, len(str(len(all_kwargs) - 1)))
    ids = [f"{i:0{width}d}" for i in range(len(all_kwargs))]
    kwargs_of = dict(zip(ids, all_kwargs))
    rows = {k: v for k, v in load_rows(out).items() if k in kwargs_of}
    # Finished runs are skipped; error rows are tried again (the error may have been the machine's).
    todo = [i for i in ids if rows.get(i, {}).get("status") != "ok"]
    done0 = len(ids) - len(todo)
    if progress is not None:
        progress.total, progress.start, progress.done = float(len(ids)), float(done0), float(done0)

    finished = [done0]

    def on_row(result: dict) -> None:
        if record and result.get("status") == "ok":
            result["run_dir"] = os.path.join("runs", result["id"])
        row = make_row(result, kwargs_of[result["id"]])
        _write_json(os.path.join(out, "rows", f"{row['id']}.json"), row)
        rows[row["id"]] = row
        finished[0] += 1
        if progress is not None:
            progress.update(finished[0])

    tasks = []
    for i in todo:
        rec = os.path.join(out, "runs", i) if record else None
        tasks.append({"id": i, "kwargs": kwargs_of[i], "record_dir": rec})
    if record:
        os.makedirs(os.path.join(out, "runs"), exist_ok=True)
    try:
        engines.run_tasks(tasks, on_row, engine, workers, ray_address)
    except KeyboardInterrupt:
        if progress is not None:
            progress.close()
        # rows/ is the source of truth: a row written just before the interrupt may not
        # have reached `rows` yet (on_row writes the file first)
        rows.update({k: v for k, v in load_rows(out).items() if k in kwargs_of})
        write_outputs(out, spec, rows, figures=False)
        raise
    if progress is not None:
        progress.close(len(ids))
    table, _ = write_outputs(out, spec, rows, figures=figures)
    return table
