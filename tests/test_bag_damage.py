"""Damaged bags (issue 25 item 4): flipped bytes, a cut file, an empty file, a garbage metadata.yaml.

`auv-dive report` and `replay` exit 2 with one line naming the file and what could be read;
`report` analyses the readable part, marked partial in metrics.json.  No DDS: files only,
made from a golden bag (tests/data/golden/case2_default: 400 samples, 4,001 messages).
"""
from __future__ import annotations

import json
import os
import shutil

import pytest

from conftest import REPO

GOLDEN = os.path.join(REPO, "tests", "data", "golden", "case2_default")
MCAP = "case2_default_0.mcap"


def _golden_counts():
    import yaml

    meta = yaml.safe_load(open(os.path.join(GOLDEN, "metadata.yaml")))["rosbag2_bagfile_information"]
    return meta["message_count"], json.loads(_scenario_record())["duration"]


def _scenario_record():
    from auv_dive_msgs_py.bag import bag_summary

    return bag_summary(GOLDEN)["metadata_records"]["auv_dive_scenario"]["scenario"]


def _copy(tmp_path, name="bag"):
    dst = tmp_path / name
    shutil.copytree(GOLDEN, dst)
    return dst


def _flip(bag, offset, n=8):
    p = bag / MCAP
    b = bytearray(p.read_bytes())
    b[offset:offset + n] = bytes(x ^ 0xFF for x in b[offset:offset + n])
    p.write_bytes(bytes(b))
    return bag


def _one_line(capsys):
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "Traceback" not in err[0] and "internal error" not in err[0], err
    return err[0]


def _report(bag, out, capsys):
    from auv_dive_sim import cli

    rc = cli.main(["report", str(bag), "--out", str(out), "--no-figures"])
    return rc, _one_line(capsys)


@pytest.mark.parametrize("offset", [2000, 90000])
def test_flipped_bytes_exit_2_and_the_readable_part_is_analysed(tmp_path, capsys, offset):
    total, duration = _golden_counts()
    bag = _flip(_copy(tmp_path), offset)
    rc, line = _report(bag, tmp_path / "rep", capsys)
    assert rc == 2
    # the chunk's CRC or its codec (zstd checks its own frames) catches the flipped bytes
    assert MCAP in line and "corrupt" in line and f"of ~{total:,} messages" in line
    assert "fails its CRC" in line or "does not decompress" in line, line
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    rec = m["recording"]
    # one 128 KiB chunk (~0.4-0.5 s of this bag) is lost, every other one read
    assert rec["partial"] is True and rec["messages_expected"] == total
    assert 0.8 * total < rec["messages_read"] < total
    assert m["truncated"] is True and 0.8 * duration < m["duration_s"] < duration
    assert rec["damage"] in line
    # the chunk's byte offset is named: the damaged chunk starts at or before the flipped bytes
    at = int(line.split("at byte ")[1].split()[0].replace(",", ""))
    assert 0 < at <= offset


@pytest.mark.parametrize("offset", [2000, 90000])
def test_replay_of_a_corrupt_bag_exits_2_before_anything_starts(tmp_path, capsys, offset):
    from auv_dive_sim import cli

    bag = _flip(_copy(tmp_path), offset)
    for rerun in ("none", "observer"):
        rc = cli.main(["replay", str(bag), "--rerun", rerun, "--out", str(tmp_path / f"rp_{rerun}"), "--quiet"])
        line = _one_line(capsys)
        assert rc == 2 and MCAP in line and "corrupt" in line, line
        assert not (tmp_path / f"rp_{rerun}" / "bag").exists()


def test_library_reads_around_a_damaged_chunk(tmp_path):
    from auv_dive_msgs_py import bag as B

    total, _ = _golden_counts()
    bag = _flip(_copy(tmp_path), 90000)
    got = []
    with pytest.raises(B.CorruptBag) as e:
        for item in B.read_bag(bag):
            got.append(item)
    assert e.value.read == len(got) < total and e.value.expected == total
    # the good messages are the golden ones, byte for byte, in order
    gold = {(t, lt): d for t, _, lt, _, d in B.read_bag(GOLDEN)}
    assert all(gold[(t, lt)] == d for t, _, lt, _, d in got)
    assert [lt for _, _, lt, _, _ in got] == sorted(lt for _, _, lt, _, _ in got)
    damage = []
    assert len(list(B.read_bag(bag, damage=damage))) == len(got) and damage[0].kind == "corrupt"


def test_cut_file_exit_2_and_partial_metrics(tmp_path, capsys):
    total, duration = _golden_counts()
    bag = _copy(tmp_path)
    p = bag / MCAP
    os.truncate(p, int(p.stat().st_size * 0.6))
    rc, line = _report(bag, tmp_path / "rep", capsys)
    assert rc == 2 and MCAP in line and "cut short at byte" in line and "messages" in line
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    # metadata.yaml is intact: it says how many there should have been
    assert m["recording"]["partial"] is True and m["recording"]["messages_expected"] == total
    assert 0.3 * duration < m["duration_s"] < 0.8 * duration


@pytest.mark.parametrize("into_header", [1, 4, 8])
def test_a_file_ending_inside_a_record_header_is_cut(tmp_path, into_header):
    """Cut 1-8 bytes into a record's opcode and length (a full disk can stop there): the
    library raises a struct error there, not EndOfFile; it is still a cut, not corruption."""
    from mcap.stream_reader import StreamReader

    from auv_dive_msgs_py import bag as B

    bag = _copy(tmp_path)
    p = bag / MCAP
    with open(p, "rb") as f:               # the byte offsets where records start
        starts, reader = [], StreamReader(f, emit_chunks=True)
        for _ in reader.records:
            starts.append(f.tell())
            if len(starts) == 6:
                break
    os.truncate(p, starts[4] + into_header)
    os.remove(bag / "metadata.yaml")
    damage = []
    got = list(B.read_bag(bag, damage=damage))
    assert [d.kind for d in damage] == ["cut"], damage
    assert damage[0].offset <= starts[4]
    assert all(gold == mine for gold, mine in zip(B.read_bag(GOLDEN), got))


def test_zero_length_file_exit_2(tmp_path, capsys):
    bag = _copy(tmp_path)
    (bag / MCAP).write_bytes(b"")
    rc, line = _report(bag, tmp_path / "rep", capsys)
    assert rc == 2 and MCAP in line and "empty (0 bytes)" in line
    assert not (tmp_path / "rep" / "metrics.json").exists()


@pytest.mark.parametrize("text", ["rosbag2_bagfile_information: [\n  {{{", "\xff\xfe garbage",
                                  "rosbag2_bagfile_information: {relative_file_paths: 7}\n"])
def test_garbage_metadata_yaml_exit_2_and_the_mcap_is_analysed_whole(tmp_path, capsys, text):
    total, duration = _golden_counts()
    bag = _copy(tmp_path)
    (bag / "metadata.yaml").write_bytes(text.encode("latin-1"))
    rc, line = _report(bag, tmp_path / "rep", capsys)
    assert rc == 2 and "metadata.yaml" in line and "not rosbag2 metadata" in line
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    # nothing is lost: the .mcap's own index says every message was read
    assert m["recording"]["partial"] is False and m["recording"]["messages_read"] == total
    assert m["duration_s"] == pytest.approx(duration) and m["truncated"] is False


def test_damaged_summary_is_read_linearly(tmp_path):
    from auv_dive_msgs_py import bag as B

    total, _ = _golden_counts()
    bag = _copy(tmp_path)
    _flip(bag, (bag / MCAP).stat().st_size - 3000)   # inside the summary section
    s = B.bag_summary(bag)
    assert not s["has_summary"] and s["damage"][0]["what"] == "summary section fails its CRC"
    damage = []
    assert len(list(B.read_bag(bag, damage=damage))) == total


def test_damaged_lz4_chunk_exit_2_not_an_internal_error(tmp_path, capsys):
    """A bag of another tool with lz4 chunks: the lz4 package reports a damaged frame as a bare
    RuntimeError ('LZ4F_...'), which was an internal error; it is damage like a zstd one."""
    from auv_dive_msgs_py.bag import bag_summary, read_bag
    from auv_dive_msgs_py.bag.writer import BagWriter
    from auv_dive_msgs_py.interface import contract as C

    total, _ = _golden_counts()
    dst = tmp_path / "lz4"
    w = BagWriter(dst, compression="lz4", chunk_size=16 * 1024)
    for name, rec in bag_summary(GOLDEN)["metadata_records"].items():
        if name != "rosbag2":     # the writer writes its own
            w.add_metadata(name, rec)
    seen = set()
    for topic, type_str, t_log, t_pub, data in read_bag(GOLDEN):
        if topic not in seen:
            w.add_topic(topic, type_str, C.TOPICS[topic].qos if topic in C.TOPICS else None)
            seen.add(topic)
        w.write(topic, data, t_log, t_pub)
    w.close()
    mcap = next(p for p in os.listdir(dst) if p.endswith(".mcap"))
    p = dst / mcap
    from mcap.reader import make_reader

    with open(p, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    # the middle of the second chunk's lz4 payload (a fixed offset moved with the bag's content)
    ci = chunks[1]
    at = ci.chunk_start_offset + ci.chunk_length // 2
    b = bytearray(p.read_bytes())
    b[at:at + 8] = bytes(x ^ 0xFF for x in b[at:at + 8])
    p.write_bytes(bytes(b))
    from auv_dive_sim import cli

    rc = cli.main(["report", str(dst), "--out", str(tmp_path / "rep"), "--no-figures"])
    line = _one_line(capsys)
    assert rc == 2 and mcap in line and "corrupt" in line, line
    rec = json.loads((tmp_path / "rep" / "metrics.json").read_text())["recording"]
    assert rec["partial"] is True and 0.8 * total < rec["messages_read"] < total
