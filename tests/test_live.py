"""The live view (issue 26): the Foxglove WebSocket bridge of a graph run and `auv-dive view`.

The client is Foxglove's own (tests/live_client: @foxglove/ws-protocol over `ws`, decoding
with @foxglove/rosmsg2-serialization from the schema the server advertised), installed by
`make live-client` (part of `make test`).
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import time

import pytest

from conftest import REPO, VENV_BIN, assert_bad_input, isolated_env, run_cli

CLIENT_DIR = os.path.join(REPO, "tests", "live_client")
CLIENT = os.path.join(CLIENT_DIR, "client.js")
LAYOUT = os.path.join(REPO, "docs", "foxglove_layout.json")
GOLDEN = os.path.join(REPO, "tests", "data", "golden")
TOPICS = ("/auv/state_estimate", "/auv/elevator_cmd")

needs_client = pytest.mark.skipif(not os.path.isdir(os.path.join(CLIENT_DIR, "node_modules", "@foxglove")),
                                  reason="the Node test client is not installed (make live-client)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s, s.getsockname()[1]


def _start_client(port, topics=TOPICS, *extra):
    return subprocess.Popen(["node", CLIENT, "--url", f"ws://127.0.0.1:{port}", "--topics", ",".join(topics),
                             "--connect-timeout", "180", "--max-seconds", "400", *map(str, extra)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _client_lines(proc, timeout=60):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"the client did not end: {err[-2000:]}")
    lines = [json.loads(ln) for ln in out.splitlines() if ln.strip()]
    assert proc.returncode == 0, (proc.returncode, err[-2000:])
    return lines


def _plain(m):
    """An rclpy message as the nested dict / list / number the JS decoder gives."""
    if hasattr(m, "get_fields_and_field_types"):
        return {f: _plain(getattr(m, f)) for f in m.get_fields_and_field_types()}
    if isinstance(m, (list, tuple)) or (hasattr(m, "tolist") and getattr(m, "ndim", 1) > 0):
        return [_plain(x) for x in list(m)]
    if isinstance(m, float) or type(m).__name__.startswith("float"):
        return float(m)
    if type(m).__name__.startswith(("int", "uint")):
        return int(m)
    return m


def _stamp_ns(d: dict) -> int:
    return int(d["header"]["stamp"]["sec"]) * 1_000_000_000 + int(d["header"]["stamp"]["nanosec"])


def _bag_by_stamp(bag, topics=TOPICS) -> dict:
    from auv_dive_msgs_py import bag as B

    out = {}
    for topic, _t, _lt, _pt, msg in B.read_messages(bag, topics=list(topics)):
        d = _plain(msg)
        out.setdefault((topic, _stamp_ns(d)), d)
    return out


def _assert_decoded_equal_bag(lines, bag, topics=TOPICS):
    """Every decoded message equals the bag's message of the same topic and stamp, exactly."""
    chans = {ln["topic"]: ln for ln in lines if ln["kind"] == "channel"}
    from auv_dive_msgs_py.interface import contract as C

    for t in topics:
        assert chans[t]["schemaName"] == C.topic_type(t) and chans[t]["encoding"] == "cdr"
        assert chans[t]["schemaEncoding"] == "ros2msg"
    want = _bag_by_stamp(bag, topics)
    got = {}
    for ln in lines:
        if ln["kind"] != "message" or ln["topic"] not in topics:
            continue
        key = (ln["topic"], _stamp_ns(ln["msg"]))
        assert key in want, f"{key} was served but is not in the bag"
        assert ln["msg"] == want[key], (key, ln["msg"], want[key])
        got[key] = ln
    return want, got


# ---------------------------------------------------------------- quick: the core
def test_check_port_range_and_types():
    from auv_dive_msgs_py.scenario.errors import BadInput
    from auv_dive_sim.live.core import check_port

    assert check_port(8765) == 8765 and check_port("1") == 1 and check_port(65535.0) == 65535
    for bad in (0, 65536, -1, "x", 8765.5, True, None, ""):
        with pytest.raises(BadInput):
            check_port(bad)


def test_port_in_use_is_bad_input_for_the_check_and_the_server():
    from auv_dive_msgs_py.scenario.errors import BadInput
    from auv_dive_sim.live.core import channel_table, check_port_free
    from auv_dive_sim.live.server import LiveServer

    s, port = _listening()
    with s:
        with pytest.raises(BadInput, match="in use"):
            check_port_free("127.0.0.1", port)
        with pytest.raises(BadInput, match="in use"):
            LiveServer(channel_table(), "127.0.0.1", port)
    check_port_free("127.0.0.1", port)   # free again once closed


def test_channel_table_schemas_are_the_bags_definitions():
    """The advertised ros2msg text of each topic is byte for byte the Schema record a recorded bag carries."""
    from mcap.reader import make_reader

    from auv_dive_sim.live.core import channel_table

    path = os.path.join(GOLDEN, "case2_default", "case2_default_0.mcap")
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    bag = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    table = {c.topic: c for c in channel_table()}
    assert set(bag) <= set(table)
    for topic, sch in bag.items():
        c = table[topic]
        assert (c.schema_name, c.schema_encoding, c.message_encoding) == (sch.name, sch.encoding, "cdr")
        assert c.schema_text.encode() == sch.data, topic


def test_log_clock_pacer_retransmissions_every():
    from auv_dive_sim.live.core import Every, LogClock, Pacer, Retransmissions

    c = LogClock(sim_time=True)
    assert c.now_ns() == 0
    c.on_clock(30_000_000)
    c.on_clock(20_000_000)   # never back
    assert c.now_ns() == 30_000_000
    wall = LogClock(sim_time=False).now_ns()
    assert abs(wall / 1e9 - time.time()) < 5
    p = Pacer(4.0, wall0=100.0)
    assert p.due(5_000_000_000) == 100.0 and p.due(7_000_000_000) == pytest.approx(100.5)
    r = Retransmissions(["/a"])
    assert r.fresh("/a", b"x") and not r.fresh("/a", b"x") and r.fresh("/a", b"y") and r.fresh("/b", b"y")
    e = Every(1_000_000_000)
    assert [t for t in range(0, 3_000_000_000, 10_000_000) if e.due(t)] == [0, 1_000_000_000, 2_000_000_000]


# ---------------------------------------------------------------- quick: the layout
def _parse_ros2msg(text: str, main: str) -> dict:
    """{type: {field: (type, is_array)}} of a complete ros2msg definition (the schema as served)."""
    sections = re.split(r"\n?={80}\n", text)
    out = {}
    for i, sec in enumerate(sections):
        name = main
        if i:
            head, _, sec = sec.partition("\n")
            assert head.startswith("MSG: "), head
            name = head[5:]
        pkg = name.split("/")[0]
        fields = {}
        for line in sec.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            typ, fname = line.split()[:2]
            if "=" in fname or "=" in typ:
                continue   # a constant
            arr = "[" in typ
            typ = typ.split("[")[0]
            if "/" not in typ and typ[0].isupper():
                typ = f"{pkg}/{typ}"
            fields[fname] = (typ.replace("/msg/", "/"), arr)
        out[name.replace("/msg/", "/")] = fields
    return out


NUMBERS = {"float64", "float32", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}


def _resolve(types: dict, typ: str, path: str) -> str:
    """The type at ``path`` (a.b[0].c, math modifiers .@... dropped) of message ``typ``."""
    path = path.split(".@", 1)[0]
    for part in path.split("."):
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(\[\d+\])?", part)
        assert m, f"bad path part {part!r}"
        fields = types[typ]
        assert m.group(1) in fields, f"{typ} has no field {m.group(1)!r}"
        typ, arr = fields[m.group(1)]
        assert bool(m.group(2)) == arr or not m.group(2), f"{part!r}: {m.group(1)} is not an array"
    return typ


def test_bridge_logs_a_sample_taken_before_its_clock_at_its_stamp():
    """Under sim time a stamped message is logged at the latest /clock, or at its own stamp when
    that is ahead by at most STAMP_LEAD_NS (it was taken before its sample's /clock: once in a
    CI run); a stamp further ahead, a message without a stamp and /clock itself keep the clock."""
    from types import SimpleNamespace

    from rclpy.serialization import serialize_message

    from auv_dive_msgs_py.interface import contract as C
    from auv_dive_msgs_py.interface import convert as cv
    from auv_dive_sim.live.core import STAMP_LEAD_NS, LogClock
    from auv_dive_sim.nodes.live_bridge import LiveBridgeNode

    logged = []
    fake = SimpleNamespace(server=SimpleNamespace(log=lambda topic, data, t: logged.append((topic, t))),
                           clock=LogClock(True), fresh=lambda topic, data: True)
    est = LiveBridgeNode._cb(fake, C.STATE_ESTIMATE)
    ref = LiveBridgeNode._cb(fake, C.REFERENCE)
    fake.clock.on_clock(620_000_000)
    for t in (630_000_000, 620_000_000, 610_000_000, 620_000_000 + STAMP_LEAD_NS,
              620_000_000 + STAMP_LEAD_NS + 10_000_000):
        est(serialize_message(cv.odometry_msg(t, [0.0, 0.0, 5.0, 0.0])))
    ref(serialize_message(cv.reference_msg(990_000_000, 5.0, 0.0)))
    assert [t for _, t in logged] == [630_000_000, 620_000_000, 620_000_000, 620_000_000 + STAMP_LEAD_NS,
                                      620_000_000, 620_000_000]
    assert fake.clock.now_ns() == 620_000_000          # the run's clock itself is not moved


def test_layout_paths_exist_in_the_served_schemas():
    """Every message path of docs/foxglove_layout.json is on a channel the bridge serves and names a field
    of its advertised schema (plots: a number); the layout shows depth + sea surface, pitch, the elevator
    command and its limits, estimates against the truth and the three diagnostics topics."""
    from auv_dive_sim.live.core import LIMITS_SCHEMA, LIMITS_TOPIC, channel_table

    served = {c.topic: _parse_ros2msg(c.schema_text, c.schema_name.replace("/msg/", "/")) for c in channel_table()}
    names = {c.topic: c.schema_name.replace("/msg/", "/") for c in channel_table()}
    with open(LAYOUT, encoding="utf-8") as f:
        doc = json.load(f)
    used = {}
    for pid, cfg in doc["configById"].items():
        paths = [p["value"] for p in cfg.get("paths", [])] + ([cfg["topicPath"]] if "topicPath" in cfg else [])
        assert paths, pid
        for value in paths:
            topic = max((t for t in [*served, LIMITS_TOPIC] if value.startswith(t + ".")), key=len, default=None)
            assert topic is not None, f"{pid}: {value!r} is on no served channel"
            rest = value[len(topic) + 1:]
            if topic == LIMITS_TOPIC:
                assert LIMITS_SCHEMA["properties"][rest]["type"] == "number", value
                leaf = "float64"
            else:
                leaf = _resolve(served[topic], names[topic], rest)
            if pid.startswith("Plot!"):
                assert leaf in NUMBERS, (value, leaf)
            used.setdefault(pid.split("!")[0], set()).add(value)
    plots = used["Plot"]
    for want in ("/auv/ground_truth.pose.pose.position.z", "/auv/state_estimate.pose.pose.position.z",
                 "/auv/sea_surface.point.z", "/auv/elevator_cmd.position[0].@degrees",
                 "/auv/live/limits.delta_max_deg", "/auv/live/limits.delta_min_deg",
                 "/auv/state_estimate.twist.twist.linear.z", "/auv/ground_truth.twist.twist.linear.z",
                 "/auv/wave_estimate.wrench.force.z", "/auv/wave_wrench.wrench.force.z"):
        assert want in plots, want
    assert any(".orientation.y.@asin" in p for p in plots)   # pitch
    assert {p.split(".")[0] for p in used["RawMessages"]} == {
        "/auv/mpc/diagnostics", "/auv/observer/diagnostics", "/auv/sim/diagnostics"}


# ---------------------------------------------------------------- quick: bad input at the edge
def test_launch_live_bad_port_is_exit_2_one_line(tmp_path):
    p = run_cli("launch", "--duration", "1", "--out", tmp_path / "a", "--live", "70000", timeout=60)
    assert_bad_input(p, "--live port", "70000", "out of range")
    s, port = _listening()
    with s:
        p = run_cli("launch", "--duration", "1", "--out", tmp_path / "b", "--live", port, timeout=60)
    assert_bad_input(p, f"--live port {port}", "in use")
    assert not (tmp_path / "b" / "bag").exists()


@pytest.mark.slow
def test_view_bad_bag_port_rate_are_exit_2_one_line(tmp_path):
    bag = os.path.join(GOLDEN, "case1_default")
    assert_bad_input(run_cli("view", tmp_path / "nope", "--port", _free_port(), timeout=60), "no such bag")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert_bad_input(run_cli("view", junk, "--port", _free_port(), timeout=60), "not an MCAP file")
    assert_bad_input(run_cli("view", bag, "--port", "0", timeout=60), "--port 0", "out of range")
    assert_bad_input(run_cli("view", bag, "--port", _free_port(), "--rate", "0", timeout=60), "--rate")
    assert_bad_input(run_cli("view", bag, "--port", _free_port(), "--rate", "inf", timeout=60), "--rate")
    s, port = _listening()
    with s:
        assert_bad_input(run_cli("view", bag, "--port", port, timeout=60), "in use")


def test_view_ctrl_c_while_waiting_stops_cleanly():
    port = _free_port()
    p = subprocess.Popen([os.path.join(VENV_BIN, "auv-dive"), "view", os.path.join(GOLDEN, "case1_default"),
                          "--port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=isolated_env())
    try:
        line = p.stdout.readline()   # serving ... waiting for a client
        assert f"ws://localhost:{port}" in line and "waiting" in line, line
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130 and err.strip() == "auv-dive: interrupted", (p.returncode, err)
    with socket.socket() as s:   # the port is free again
        s.bind(("127.0.0.1", port))


@pytest.mark.slow
@pytest.mark.needs_workspace
def test_bridge_node_port_in_use_is_exit_2_one_line():
    from auv_dive_sim.graph.ros2_shim import run_command

    s, port = _listening()
    with s:
        argv, env = run_command("auv_dive_sim", "live_bridge", ["--ros-args", "-p", f"port:={port}"],
                                isolated_env())
        p = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)
    assert_bad_input(p, f"live_bridge: port {port} on 127.0.0.1 is in use")
    argv, env = run_command("auv_dive_sim", "live_bridge", ["--ros-args", "-p", "port:=99999"], isolated_env())
    assert_bad_input(subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60),
                     "live_bridge: port 99999 is out of range")


# ---------------------------------------------------------------- slow: a real client
@pytest.mark.slow
@pytest.mark.needs_workspace
@needs_client
def test_launch_live_client_decodes_what_the_bag_holds_and_a_leaving_client_disturbs_nothing(tmp_path):
    """During `auv-dive launch --live PORT` one client decodes every /auv/state_estimate and
    /auv/elevator_cmd message with the advertised schemas (each equals the bag's message of the same
    stamp, and none of the bag's is missing: the sim waits for the bridge), while a second client
    leaves after 100 messages: the run completes (exit 0, a whole bag, metrics.json)."""
    port = _free_port()
    full = _start_client(port)
    leaver = _start_client(port, TOPICS, "--disconnect-after", 100)
    try:
        p = run_cli("launch", "--case", "2", "--duration", "4", "--out", tmp_path / "run", "--live", port,
                    "--no-figures", "--quiet", timeout=400)
        lines = _client_lines(full)
        left = _client_lines(leaver)
    finally:
        for c in (full, leaver):
            if c.poll() is None:
                c.kill()
                c.wait()
    assert p.returncode == 0, p.stderr
    bag = tmp_path / "run" / "bag"
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["recording"]["complete"] is True
    assert metrics["graph"]["topics"]["/auv/state_estimate"] == 400
    assert left[-1]["kind"] == "end" and left[-1]["reason"] == "disconnect-after"
    assert sum(left[-1]["messages"].values()) == 100
    assert lines[-1]["kind"] == "end" and lines[-1]["reason"] == "closed"   # the bridge stopped with the run
    want, got = _assert_decoded_equal_bag(lines, bag)
    assert set(got) == set(want) and len(want) == 800
    # log times on the run's clock: sim time, within a step of the stamp
    for ln in (ln for ln in lines if ln["kind"] == "message"):
        assert 0 <= int(ln["logTime"]) - _stamp_ns(ln["msg"]) <= 20_000_000, ln
    log = (tmp_path / "run" / "logs" / "live.log").read_text()
    assert "served" in log and "Traceback" not in log


@pytest.mark.slow
@needs_client
def test_view_serves_a_bag_the_client_decodes():
    bag = os.path.join(GOLDEN, "case2_default")
    port = _free_port()
    client = _start_client(port, (*TOPICS, "/auv/live/limits"))
    try:
        p = run_cli("view", bag, "--port", port, "--rate", "4", timeout=120)
        lines = _client_lines(client)
    finally:
        if client.poll() is None:
            client.kill()
            client.wait()
    assert p.returncode == 0, p.stderr
    m = re.search(r"played (\d+) messages of (\d+) topics in ([\d.]+) s \(bag ([\d.]+) s at x4\)", p.stdout)
    assert m, p.stdout
    played, wall, dur = int(m.group(1)), float(m.group(3)), float(m.group(4))
    from auv_dive_msgs_py.bag import bag_summary

    assert played == bag_summary(bag)["message_count"]
    assert wall >= dur / 4   # paced: never faster than R x real time
    want, got = _assert_decoded_equal_bag(lines, bag)
    assert set(got) == set(want)
    # the log time is the bag's
    from auv_dive_msgs_py import bag as B

    log_times = {(t, lt) for t, _ty, lt, _pt, _d in B.read_bag(bag, topics=list(TOPICS))}
    assert {(ln["topic"], int(ln["logTime"])) for ln in lines if ln["kind"] == "message"
            and ln["topic"] in TOPICS} == log_times
    limits = [ln["msg"] for ln in lines if ln["kind"] == "message" and ln["topic"] == "/auv/live/limits"]
    sc = json.loads(bag_summary(bag)["metadata_records"]["auv_dive_scenario"]["scenario"])
    assert limits and all(d == {"delta_max_deg": sc["delta_max_deg"], "delta_min_deg": -sc["delta_max_deg"],
                                "rate_max_deg_s": sc["rate_max_deg_s"]} for d in limits)
    assert not any(isinstance(v, float) and math.isnan(v) for d in limits for v in d.values())
