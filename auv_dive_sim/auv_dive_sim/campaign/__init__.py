"""Campaigns: many in-process runs over Scenario fields x seeds, one table of results (issue 15).

    from auv_dive_sim import sweep
    t = sweep(vary={"observer": ["nroo", "foo"], "Hs": [0.5, 0.88]}, seeds="0-19",
              set={"duration": 30}, out="runs/obs-sweep")
    t["depth.overshoot_m"]; t.where(observer="foo"); t.rows

`auv-dive sweep` is the same thing on the command line (campaign.run has the
directory layout; spec the field/alias/type rules; engines local and Ray).
"""
from __future__ import annotations

from .spec import SweepSpec, load_spec_file, parse_seeds  # noqa: F401
from .table import Table  # noqa: F401


def sweep(vary: dict | None = None, seeds=None, set: dict | None = None, out: str | None = None, *,  # noqa: A002
          spec: str | None = None, workers: int | None = None, engine: str | None = None,
          ray_address: str | None = None, record: bool = False, progress: bool = False,
          figures: bool = True) -> Table:
    """Run the cartesian product of `vary` ({field: [values]}) x `seeds` over `set` ({field: value}).

    Field names are Scenario fields or their flag spellings (hs, beta, depth-ref, ...);
    values may be typed or text. `seeds`: "0-99", "0,3,7", an int or a list. `out`:
    the sweep directory (resumable; results.csv, summary.*, figures/); None runs
    in a temporary directory that is removed afterwards. `spec`: a YAML spec file
    (`vary`/`seeds`/`set`/`workers`/`engine`/...), the arguments override it.
    Returns the Table of every run (status "ok" or "error" per row).
    """
    import os
    import shutil
    import tempfile

    from ..progress import Progress
    from .run import run_sweep

    fixed = set
    opts: dict = {}
    sp = SweepSpec()
    if spec is not None:
        sp, opts = load_spec_file(spec)
    for k, v in (fixed or {}).items():
        sp.add_set(str(k), v, where="set")
    for k, v in (vary or {}).items():
        sp.add_vary(str(k), v if isinstance(v, (list, tuple, str)) else [v], where="vary")
    if seeds is not None:
        sp.seeds = parse_seeds(seeds, where="seeds")
    sp.check()
    out = out if out is not None else opts.get("out")
    tmp = None
    if out is None:
        tmp = tempfile.mkdtemp(prefix="auv-dive-sweep-")
        out = os.path.join(tmp, "sweep")
    bar = Progress(1, "sweep", "runs", rate_unit="runs/s") if progress else None
    try:
        return run_sweep(sp, out, workers=workers if workers is not None else opts.get("workers"),
                         engine=opts.get("engine", "local") if engine is None else engine,
                         ray_address=ray_address or opts.get("ray_address"),
                         record=record or bool(opts.get("record")), progress=bar,
                         figures=figures and tmp is None)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
