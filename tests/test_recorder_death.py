"""Recorder death and a full disk (issue 25 item 5): exit 1, one line naming the kept partial bag, which
is re-indexed (rosbags and mcap open it), and metrics.json from what was kept, marked partial.

The full disk is the write-layer fault injection of auv_dive_msgs_py.bag.diskfull
(AUV_DIVE_INJECT_ENOSPC=SITE=BYTES): unprivileged, no mount.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from conftest import REPO, VENV_BIN, isolated_env, sigint_default

GOLDEN = os.path.join(REPO, "tests", "data", "golden", "case2_default")


def _opened_by_every_reader(bag) -> int:
    """The message count, the same through rosbags, mcap's indexed reader and our reader."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    from auv_dive_msgs_py import bag as B

    with Reader(str(bag)) as r:
        n_rosbags = sum(1 for _ in r.messages())
        assert r.message_count == n_rosbags
    (mcap,) = [p for p in os.listdir(bag) if p.endswith(".mcap")]
    with open(os.path.join(bag, mcap), "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None          # indexed: summary + footer
        n_mcap = sum(1 for _ in reader.iter_messages())
    assert n_rosbags == n_mcap == B.verify_bag(str(bag)) == B.bag_summary(str(bag))["message_count"]
    return n_mcap


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err and "internal error" not in err, err
    return lines[0]


# --- the write layer: a broken writer, re-indexing ------------------------------------------
def _write_golden(dst, site):
    from auv_dive_msgs_py.bag import BagWriter, read_bag

    w = BagWriter(dst, canonicalize=False, fault_site=site)
    w.add_metadata("auv_dive_scenario", {"scenario": "{}"})   # written outside the chunks, as the recorder does
    written = []
    try:
        for topic, _, lt, pt, data in read_bag(GOLDEN):
            attempt = (topic, lt, data)
            w.write(topic, data, lt, pt)
            written.append(attempt)
    except OSError as e:
        err = e
        written.append(attempt)       # the write that failed may have reached the file: a reader may find it
    else:
        err = None
    w.close()
    return written, err


def test_enospc_breaks_the_writer_and_recovery_keeps_every_readable_message(tmp_path, monkeypatch):
    import errno

    from auv_dive_msgs_py import bag as B
    from auv_dive_msgs_py.bag.recover import needs_recovery, recover_bag

    monkeypatch.setenv("AUV_DIVE_INJECT_ENOSPC", "unit=60000")
    bag = tmp_path / "b"
    written, err = _write_golden(bag, "unit")
    assert err is not None and err.errno == errno.ENOSPC and 0 < len(written) < 4001   # the last one failed
    # closed without finishing: no summary, no metadata.yaml (a summary behind a torn chunk is unreadable)
    assert not (bag / "metadata.yaml").exists() and needs_recovery(bag)
    damage = []
    readable = [(t, lt, d) for t, _, lt, _, d in B.read_bag(bag, damage=damage)]
    assert 0 < len(readable) <= len(written) and damage[0].kind == "cut"
    assert readable == written[:len(readable)]          # the first messages, byte for byte
    # re-indexing under a full disk leaves the original as it was
    monkeypatch.setenv("AUV_DIVE_INJECT_ENOSPC", "recover=1000")
    before = (bag / "b_0.mcap").read_bytes()
    with pytest.raises(OSError):
        recover_bag(bag)
    assert (bag / "b_0.mcap").read_bytes() == before and sorted(os.listdir(tmp_path)) == ["b"]
    from auv_dive_sim.partial_bag import keep_partial_bag

    assert "not re-indexed: disk full" in keep_partial_bag(bag)
    monkeypatch.delenv("AUV_DIVE_INJECT_ENOSPC")
    r = recover_bag(bag)
    assert r["messages"] == len(readable) and not needs_recovery(bag)
    assert [(t, lt, d) for t, _, lt, _, d in B.read_bag(bag)] == readable
    assert _opened_by_every_reader(bag) == len(readable)
    assert "auv_dive_scenario" in B.bag_summary(bag)["metadata_records"]   # the run's record survives


# --- simulate and the results writes --------------------------------------------------------
@pytest.mark.parametrize("site", ["simulate", "results"])
def test_simulate_on_a_full_disk_is_one_line_and_exit_1(tmp_path, monkeypatch, capsys, site):
    from auv_dive_sim import cli

    monkeypatch.setenv("AUV_DIVE_INJECT_ENOSPC", f"{site}=60000" if site == "simulate" else "results=100")
    out = tmp_path / "run"
    rc = cli.main(["simulate", "--case", "2", "--duration", "3", "--out", str(out), "--no-figures", "--quiet"])
    line = _one_line(capsys.readouterr().err)
    assert rc == 1 and line.startswith("auv-dive: disk full: ") and "kept" in line, line
    monkeypatch.delenv("AUV_DIVE_INJECT_ENOSPC")
    if site == "simulate":   # the bag sink failed: its partial bag, re-indexed, named
        bag = out / ".partial" / "bag"
        assert f"kept the partial bag {bag} (" in line and "re-indexed" in line
        n = _opened_by_every_reader(bag)
        assert f"{n:,} messages" in line and 0 < n < 3001
    else:                    # the bag was whole; metrics.json could not be written
        assert "metrics.json" in line and f"kept bag in {out}" in line
        assert _opened_by_every_reader(out / "bag") > 3000 and not (out / "metrics.json").exists()


# --- launch: SIGKILL of the recorder, a full disk under the recorder --------------------------
def _children(pid: int) -> list:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _launch(out, duration, env=None):
    return subprocess.Popen([os.path.join(VENV_BIN, "auv-dive"), "launch", "--case", "1", "--duration",
                             str(duration), "--out", str(out), "--quiet", "--no-figures"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env=env or isolated_env(), preexec_fn=sigint_default)


def _check_kept(out, line, n_samples_max):
    bag = out / "bag"
    assert f"kept the partial bag {bag} (" in line and "re-indexed" in line, line
    n = _opened_by_every_reader(bag)
    assert f"{n:,} messages" in line
    m = json.loads((out / "metrics.json").read_text())
    assert m["recording"]["partial"] is True and m["recording"]["complete"] is False
    assert m["truncated"] is True and 0 < m["duration_s"] < n_samples_max
    assert not (out / ".partial").exists()
    return m


@pytest.mark.slow
@pytest.mark.needs_workspace
def test_sigkill_of_the_recorder_mid_launch(tmp_path):
    out = tmp_path / "run"
    p = _launch(out, 30)
    try:
        part = out / ".partial" / "bag" / "bag_0.mcap"
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and not (part.exists() and part.stat().st_size > 60_000):
            time.sleep(0.2)
        assert part.exists(), p.stderr.read() if p.poll() is not None else "no bag"
        rec = [c for c in _children(p.pid) if "/recorder " in _cmdline(c)]
        assert len(rec) == 1, [_cmdline(c) for c in _children(p.pid)]
        os.kill(rec[0], signal.SIGKILL)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    line = _one_line(err)
    assert p.returncode == 1 and "the recorder died (killed by SIGKILL" in line, line
    _check_kept(out, line, 30.0)


@pytest.mark.slow
@pytest.mark.needs_workspace
def test_full_disk_under_the_recorder_mid_launch(tmp_path):
    out = tmp_path / "run"
    p = _launch(out, 10, env=isolated_env(AUV_DIVE_INJECT_ENOSPC="recorder=60000"))
    try:
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    line = _one_line(err)
    assert p.returncode == 1 and line.startswith("auv-dive: error: disk full: ") and "(recorder)" in line, line
    assert "earlier write" not in line          # the first failure is the one named
    _check_kept(out, line, 10.0)
