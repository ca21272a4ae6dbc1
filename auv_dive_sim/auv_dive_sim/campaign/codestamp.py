"""The code a campaign directory's rows were computed by (sweep.json / scorecard.json "code").

A resume runs only the missing rows; after a change to the model, an observer or a
controller the kept rows would be of the old code and the new ones of the new, reported
as one table.  ``current`` hashes the project's own packages as imported (every .py and
.json file under them: the stored gains are data the loop uses) and ``check_resume``
refuses a directory made by other code.  A user's ``MODULE:FACTORY`` controller is not
in the stamp (its module is outside the project).
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import os

from auv_dive_msgs_py.scenario.errors import BadInput

__all__ = ["PACKAGES", "code_stamp", "current", "check_resume"]

PACKAGES = ("auv_dive_msgs_py", "auv_dive_observer", "auv_dive_mpc", "auv_dive_sim")
SUFFIXES = (".py", ".json")


def _files(root: str):
    for d, dirs, files in os.walk(root):
        dirs[:] = sorted(x for x in dirs if x != "__pycache__" and not x.startswith("."))
        for f in sorted(files):
            if f.endswith(SUFFIXES):
                yield os.path.join(d, f)


def code_stamp(roots: dict) -> str:
    """16 hex digits of sha256 over (package, relative path, content) of every file under
    ``roots`` ({package name: directory})."""
    h = hashlib.sha256()
    for name in sorted(roots):
        root = roots[name]
        for path in _files(root):
            h.update(f"{name}/{os.path.relpath(path, root)}\0".encode())
            with open(path, "rb") as f:
                h.update(f.read())
            h.update(b"\0")
    return h.hexdigest()[:16]


@functools.cache
def current() -> str:
    """The stamp of the code running now: ``PACKAGES`` as imported (computed once per process)."""
    return code_stamp({p: os.path.dirname(importlib.import_module(p).__file__) for p in PACKAGES})


def check_resume(out: str, old: dict, now: str, what: str) -> str | None:
    """BadInput when the directory ``out`` (its json ``old``) was made by code other than
    ``now``; a note (str) for a directory from before stamps, which is resumed."""
    was = old.get("code")
    if was is None:
        return (f"auv-dive: note: {out} has no code stamp (made before stamps were kept): its "
                f"rows are kept as they are, whatever code computed them")
    if was != now:
        raise BadInput(f"{out} holds a {what} of other code (stamp {was}, this code {now}): a resume would "
                       "mix the two in one table; use a new --out")
    return None
