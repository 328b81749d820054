"""The Foxglove bridge, checked with a client we did not write: the Foxglove WebSocket
protocol's reference client (@foxglove/ws-protocol from the npm registry, run by node),
decoding with the parser and CDR reader the Foxglove app uses. It lists the channels,
subscribes, decodes what was published, tunes the controller and reads the refusal of
a bad value with the node's own reason. Then the pieces without ROS: value typing,
names, decimation, who can reach the server, and the layout file."""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
from pathlib import Path

import pytest
from heli_foxglove.tuning import RefusedValue, split_name

from heli_common.parameter_values import (
    BOOL,
    DOUBLE,
    DOUBLE_ARRAY,
    INTEGER,
    STRING_ARRAY,
    ParamError,
    inferred_type,
    typed,
)
from heli_foxglove import access, channels, layout

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
CLIENT = Path(__file__).parent / "foxglove_client"
URL = re.compile(r"Foxglove WebSocket server on (wss?://[\d.]+:\d+)")


def _client_problem() -> str | None:
    """Why the reference client cannot run here, or None (it is installed on demand)."""
    if shutil.which("node") is None:
        return "node is not installed: the reference client (@foxglove/ws-protocol) runs on it"
    if (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        return None
    if shutil.which("npm") is None:
        return "npm is not installed: it installs the reference client (test/foxglove_client)"
    out = subprocess.run(["npm", "ci", "--no-audit", "--no-fund"], cwd=CLIENT,
                         capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        return f"npm ci in {CLIENT} failed: {out.stderr.strip()[-300:]}"
    return None


@pytest.fixture(scope="module")
def client():
    problem = _client_problem()
    if problem:
        pytest.skip(problem)

    def run(url: str, *args: str, timeout: float = 40.0) -> list[dict]:
        out = subprocess.run(["node", str(CLIENT / "client.cjs"), url, *args],
                             capture_output=True, text=True, timeout=timeout)
        events = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
        assert events and events[-1]["event"] == "closed", out.stdout[-2000:] + out.stderr
        return events

    def start(url: str, *args: str) -> subprocess.Popen:
        """The client in the background, its output to a file: a pipe nobody reads
        meanwhile fills up and blocks the client's writes, and with them its session."""
        out = tempfile.TemporaryFile("w+")
        proc = subprocess.Popen(["node", str(CLIENT / "client.cjs"), url, *args],
                                stdout=out, stderr=subprocess.STDOUT, text=True)
        proc.output_file = out
        return proc

    run.start = start
    return run


def events_of(proc: subprocess.Popen, timeout: float = 30.0) -> list[dict]:
    """The events of a client started in the background (client.start), once it ends."""
    proc.wait(timeout=timeout)
    proc.output_file.seek(0)
    out = proc.output_file.read()
    proc.output_file.close()
    events = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert events and events[-1]["event"] == "closed", out[-2000:]
    return events


def start_bridge(processes, **params) -> str:
    """A bridge process on a free port; its URL once it serves."""
    from heli_bringup.processes import start_node

    proc = start_node("heli_foxglove", "bridge", params={"port": 0, **params})
    processes.append(proc)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        for line in list(proc.lines):
            m = URL.search(line)
            if m:
                return m.group(1)
        assert proc.poll() is None, f"the bridge exited:\n{proc.output()}"
        time.sleep(0.05)
    pytest.fail(f"the bridge did not serve within 30 s:\n{proc.output()}")


def handshake(port: int, origin: str | None = None, *, origins: tuple[str, ...] = (),
              timeout: float = 10.0) -> tuple[int, object, socket.socket]:
    """A browser's WebSocket handshake, byte by byte: (HTTP status, the serverInfo
    message after a 101 or the refusal's text, the open socket)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    key = base64.b64encode(os.urandom(16)).decode()
    lines = ["GET / HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket",
             "Connection: Upgrade", f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13",
             "Sec-WebSocket-Protocol: foxglove.sdk.v1"]
    lines += [f"Origin: {o}" for o in ((origin,) if origin else ()) + origins]
    sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    f = sock.makefile("rb")
    status = int(f.readline().split()[1])
    headers = {}
    while (line := f.readline().strip()):
        name, _, value = line.decode().partition(":")
        headers[name.strip().lower()] = value.strip()
    if status != 101:
        return status, f.read(int(headers.get("content-length", 0))).decode(), sock
    b0, b1 = f.read(2)                   # the server's first frame: serverInfo, text
    n = b1 & 0x7F
    n = struct.unpack(">H", f.read(2))[0] if n == 126 else (
        struct.unpack(">Q", f.read(8))[0] if n == 127 else n)
    assert b0 & 0x0F == 1, f"opcode {b0 & 0x0F}"
    return status, json.loads(f.read(n)), sock


def closed_by_peer(sock: socket.socket, timeout: float = 10.0) -> bool:
    """Whether the other end closes sock within timeout (whatever it sends first)."""
    sock.settimeout(timeout)
    try:
        while sock.recv(65536):
            pass
    except TimeoutError:
        return False
    except ConnectionError:
        pass
    return True


def measurement(k: int):
    """Sample k of a made-up run: every field distinct, none a round number."""
    from heli_msgs.msg import Measurement

    m = Measurement()
    m.header.stamp.sec, m.header.stamp.nanosec = 100 + k // 500, (k % 500) * 2_000_000 + 7
    m.header.frame_id = "rig" if k % 2 else ""   # the CDR offsets move with it
    m.seq = k
    (m.pitch, m.elevation, m.travel, m.pitch_rate, m.elevation_rate, m.travel_rate,
     m.v_f, m.v_b) = (0.001 * k + 0.1 * i + 1 / 3 for i in range(8))
    return m


def publish_while(executor, proc: subprocess.Popen, rate_hz: float = 200.0,
                  timeout: float = 30.0) -> dict[int, object]:
    """Publish measurement(k) at rate_hz until the client process ends."""
    from rclpy.node import Node

    from heli_common import interfaces
    from heli_msgs.msg import Measurement

    node = Node("fake_plant", context=executor.context)
    executor.add_node(node)
    pub = node.create_publisher(Measurement, interfaces.MEASUREMENT, interfaces.PUBLISH_QOS)
    sent = {}
    k = 0
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        sent[k] = measurement(k)
        pub.publish(sent[k])
        k += 1
        executor.spin_once(timeout_sec=1.0 / rate_hz)
    return sent


def test_the_reference_client_lists_every_heli_topic_with_its_schema_and_decodes_what_was_published(
        client, processes, executor):
    """Each decoded measurement equals the one published with its seq, bit for bit;
    between the first and the last received, none is missing."""
    from heli_bag import bagio

    url = start_bridge(processes)
    proc = client.start(url, "--decode", "/heli/measurement", "--messages", "300",
                        "--seconds", "30")
    sent = publish_while(executor, proc)
    events = events_of(proc)
    advertised = {ch["topic"]: ch for e in events if e["event"] == "channels"
                  for ch in e["channels"]}
    store = bagio.project_typestore()
    for topic, msgtype in channels.KNOWN_TOPICS.items():
        ch = advertised[topic]
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == (
            "cdr", "ros2msg", msgtype)
        assert ch["schema"] == store.generate_msgdef(msgtype, ros_version=2)[0]
    got = [e for e in events if e["event"] == "message"]
    assert len(got) >= 300, f"{len(got)} messages decoded"
    seqs = [e["data"]["seq"] for e in got]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a message was lost or reordered"
    fields = ("pitch", "elevation", "travel", "pitch_rate", "elevation_rate", "travel_rate",
              "v_f", "v_b")
    for e in got:
        data, m = e["data"], sent[e["data"]["seq"]]
        assert data["header"]["stamp"] == {"sec": m.header.stamp.sec,
                                           "nanosec": m.header.stamp.nanosec}
        assert data["header"]["frame_id"] == m.header.frame_id
        assert [data[f] for f in fields] == [getattr(m, f) for f in fields]
    times = [int(e["logTime"]) for e in got]
    assert times == sorted(times)


def test_decimation_forwards_one_message_in_n_from_a_bridge_below_the_loop(
        client, processes, executor):
    url = start_bridge(processes, **{"decimation.measurement": 5})
    bridge = processes[-1].pid   # below the loop: SCHED_BATCH at nice 10, every thread
    threads = [int(t) for t in os.listdir(f"/proc/{bridge}/task")]
    assert {os.sched_getscheduler(t) for t in threads} == {os.SCHED_BATCH}
    assert {os.getpriority(os.PRIO_PROCESS, t) for t in threads} == {10}
    proc = client.start(url, "--decode", "/heli/measurement", "--messages", "40",
                        "--seconds", "30")
    publish_while(executor, proc)
    seqs = [e["data"]["seq"] for e in events_of(proc) if e["event"] == "message"]
    assert len(seqs) >= 40 and {b - a for a, b in zip(seqs, seqs[1:])} == {5}, seqs


def _parameter(events, request_id, name):
    for e in events:
        if e["event"] == "parameters" and e["id"] == request_id:
            return next((p for p in e["parameters"] if p["name"] == name), None)
    raise AssertionError(f"no answer to {request_id}: {events}")


def test_the_parameters_panel_retunes_the_controller_and_a_refusal_comes_back_with_its_reason(
        client, processes):
    from heli_bringup.processes import start_node

    processes.append(start_node("heli_control", "controller",
                                params_files=[str(CONFIG / "part3_lqr_integral.yaml")]))
    url = start_bridge(processes, read_only=False)
    viewer = start_bridge(processes)   # read_only by default
    deadline = time.monotonic() + 60.0   # the controller imports python-control first
    while not any(p["name"] == "/controller.Q"
                  for e in client(url, "--get", "--answered", "--seconds", "5")
                  if e["event"] == "parameters" for p in e["parameters"]):
        assert time.monotonic() < deadline, "the bridge never listed /controller.Q"
    # Until every request is answered and two statuses decoded: the gains at the start
    # and the ones the accepted change put in force.
    events = client(url, "--get", "--decode", "/heli/controller/status",
                    "--set", "/controller.Q=[-1, 25, 90, 50, 40]",
                    "--set", "/controller.Q=[200, 25, 90, 50, 40]",
                    "--set", '/controller.zeta="fast"', "--messages", "2", "--answered",
                    "--seconds", "30")
    q = _parameter(events, "get", "/controller.Q")
    assert q == {"name": "/controller.Q", "type": "float64_array",
                 "value": [90, 25, 90, 50, 40]}
    assert _parameter(events, "get", "/controller.zeta")["type"] == "float64"
    errors = [e["message"] for e in events if e["event"] == "status" and e["level"] == 2]
    refusal = next(m for m in errors if m.startswith("/controller refused Q"))
    assert "Q must be positive semi-definite; its smallest eigenvalue is -1" in refusal
    assert _parameter(events, "set-0", "/controller.Q")["value"] == [90, 25, 90, 50, 40]
    assert _parameter(events, "set-1", "/controller.Q")["value"] == [200, 25, 90, 50, 40]
    assert any('/controller.zeta="fast" must be a number' in m for m in errors), errors
    # the new gains are in force: the status topic says so
    statuses = [e["data"] for e in events if e["event"] == "message"]
    assert statuses[0]["q"]["data"][0] == 90.0
    assert statuses[-1]["q"]["data"][0] == 200.0 and statuses[-1]["k"] != statuses[0]["k"]

    events = client(viewer, "--set", "/controller.Q=[300, 25, 90, 50, 40]", "--seconds", "5")
    (info,) = [e["info"] for e in events if e["event"] == "serverInfo"]
    assert "parameters" not in info["capabilities"]
    events = client(url, "--get", "--answered", "--seconds", "10")
    assert _parameter(events, "get", "/controller.Q")["value"] == [200, 25, 90, 50, 40]


def test_tls_when_asked_and_plain_websocket_refused_then(client, processes, tmp_path):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed: it makes the test's certificate")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                    "-subj", "/CN=localhost", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True, timeout=60)
    url = start_bridge(processes, tls_cert=str(cert), tls_key=str(key))
    assert url.startswith("wss://")
    events = client(url, "--insecure", "--seconds", "3")
    assert any(e["event"] == "channels" for e in events)
    plain = client(url.replace("wss://", "ws://"), "--seconds", "3")
    assert not any(e["event"] == "channels" for e in plain)


def test_heli_up_foxglove_serves_the_running_graph_with_the_schemas_its_bag_carries(
        client, tmp_path):
    """A realtime run with --record and --foxglove: the client decodes live samples, and
    the bag's type definitions are the schemas the client was given (the layout's
    paths read both); the bridge stops with the rest, at Ctrl-C once the client has
    had its messages."""
    bag = tmp_path / "bag"
    env = dict(os.environ, HELI_CONFIG_PATH=str(Path(__file__).parent / "scenarios"))
    up = subprocess.Popen(["heli", "up", "open_loop", "--realtime", "--duration", "120",
                           "--record", str(bag), "--foxglove", "--foxglove-port", "0"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                          start_new_session=True)
    lines = []
    try:
        url = None
        deadline = time.monotonic() + 40.0
        while url is None and time.monotonic() < deadline:
            line = up.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = URL.search(line)
            url = m.group(1) if m else None
        assert url, "".join(lines)
        events = client(url, "--decode", "/heli/measurement", "--messages", "20",
                        "--seconds", "20")
        os.killpg(up.pid, signal.SIGINT)
        out, _ = up.communicate(timeout=60)
    finally:
        if up.poll() is None:
            os.killpg(up.pid, 9)
            up.wait()
    out = "".join(lines) + out
    assert up.returncode == 0, out
    assert "[foxglove]" in out and "stopped ws://" in out
    got = [e["data"] for e in events if e["event"] == "message"]
    assert len(got) >= 20 and all(m["seq"] >= 0 for m in got)
    schemas = {ch["topic"]: ch["schema"] for e in events if e["event"] == "channels"
               for ch in e["channels"]}
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        carried = {c.topic: c.msgdef.data for c in reader.connections}
    for topic in ("/heli/measurement", "/heli/voltages", "/heli/state_true"):
        assert carried[topic] == schemas[topic], topic


def test_the_bridge_serves_viewers_only_and_refuses_a_web_page_that_is_not_the_foxglove_app(
        processes):
    """A browser sends its page's Origin and the page cannot change it: a web site open
    in the lab PC's browser is refused; the Foxglove app and native clients (no Origin)
    are served, without the parameters capability unless read_only:=false."""
    url = start_bridge(processes)
    proc = processes[-1]
    port = int(url.rsplit(":", 1)[1])
    status, text, sock = handshake(port, "https://evil.example")
    sock.close()
    assert status == 403 and "Origin 'https://evil.example' is not the Foxglove app's" in text
    for origin in (None, "https://app.foxglove.dev"):
        status, info, sock = handshake(port, origin)
        sock.close()
        assert status == 101, (origin, info)
        assert info["op"] == "serverInfo" and "parameters" not in info["capabilities"]
    deadline = time.monotonic() + 10.0
    while "refused a connection: Origin 'https://evil.example'" not in proc.output():
        assert time.monotonic() < deadline, proc.output()
        time.sleep(0.05)
    tuner = start_bridge(processes, read_only=False)
    status, info, sock = handshake(int(tuner.rsplit(":", 1)[1]), "https://app.foxglove.dev")
    sock.close()
    assert status == 101 and "parameters" in info["capabilities"]


def test_a_bridge_beyond_localhost_without_tls_is_refused_naming_both_ways_out(processes):
    from heli_bringup.processes import start_node

    proc = start_node("heli_foxglove", "bridge", params={"port": 0, "address": "0.0.0.0"})
    processes.append(proc)
    assert proc.popen.wait(timeout=60) == 2, proc.output()
    out = proc.output()
    assert "address='0.0.0.0' is not localhost" in out
    assert "heli foxglove --tls-cert PEM --tls-key PEM" in out and "--insecure" in out
    assert "Foxglove WebSocket server on" not in out


@pytest.fixture
def gated():
    """The SDK's server on a free loopback port behind a Gate, in this process."""
    import foxglove
    from heli_foxglove.gate import Gate

    server = foxglove.start_server(name="test", host="127.0.0.1", port=0,
                                   context=foxglove.Context())
    refused = []
    gate = Gate("127.0.0.1", 0, server.port, list(access.APP_ORIGINS), refused=refused.append)
    yield gate, server, refused
    gate.stop()
    server.stop()


def test_the_gate_refuses_any_origin_but_the_apps_and_passes_the_rest_to_the_sdk(gated):
    gate, _server, refused = gated
    for origin in ("https://evil.example", "null", "file://", "http://localhost:8080",
                   "https://app.foxglove.dev.evil.example"):
        status, text, sock = handshake(gate.port, origin)
        assert status == 403 and repr(origin) in text, (origin, text)
        assert closed_by_peer(sock)
    status, text, sock = handshake(gate.port, origins=("https://app.foxglove.dev",
                                                       "https://evil.example"))
    assert status == 403 and "2 Origin headers" in text
    assert len(refused) == 6 and gate.refusals == 6
    for origin in (None, "https://app.foxglove.dev", "https://studio.foxglove.dev",
                   "https://APP.foxglove.dev/"):
        status, info, sock = handshake(gate.port, origin)
        sock.close()
        assert status == 101 and info["op"] == "serverInfo", (origin, info)
    assert gate.refusals == 6


def test_a_connection_around_the_gate_to_the_sdks_port_is_cut(gated):
    """A page can try every port of 127.0.0.1: one that finds the SDK's is cut, the
    connections through the gate are not."""
    gate, server, _ = gated
    status, _, through = handshake(gate.port)
    assert status == 101
    status, _, around = handshake(server.port)
    assert status == 101     # the SDK itself accepts anyone: hence the gate
    host, port = around.getsockname()
    here = f"{host}:{port}"
    assert gate.cut_bypassers() == [here]
    assert closed_by_peer(around)
    assert gate.cut_bypassers() == []
    through.close()


# -- without ROS --------------------------------------------------------------------

def test_a_value_is_typed_as_the_node_declared_it_or_refused_naming_value_and_type():
    assert typed("/c.zeta", 1, DOUBLE) == 1.0 and isinstance(
        typed("/c.zeta", 1, DOUBLE), float)
    assert typed("/c.Q", [90, 25, 90], DOUBLE_ARRAY) == [90.0, 25.0, 90.0]
    assert typed("/c.n", 2.0, INTEGER) == 2
    assert typed("/c.on", True, BOOL) is True
    assert typed("/e.measured", ["pitch"], STRING_ARRAY) == ["pitch"]
    for kind, value, why in ((DOUBLE, "fast", '/c.x="fast" must be a number: the node '
                              "declares it a double"),
                             (INTEGER, 2.5, "must be a whole number"),
                             (BOOL, 1, "must be true or false"),
                             (DOUBLE_ARRAY, 3.0, "must be an array"),
                             (DOUBLE_ARRAY, [1, "a"], "must be an array of numbers"),
                             (DOUBLE, None, "cannot be unset")):
        with pytest.raises(ParamError, match=re.escape(why)):
            typed("/c.x", value, kind)
    assert inferred_type("/c.x", [1, 2.5]) == DOUBLE_ARRAY
    assert split_name("/controller.qos_overrides./x.depth") == (
        "/controller", "qos_overrides./x.depth")
    with pytest.raises(RefusedValue, match="must be /node.parameter"):
        split_name("Q")


def test_decimation_counts_the_messages_taken():
    every_third = channels.Decimator(3)
    assert [every_third.passes() for _ in range(7)] == [True, False, False] * 2 + [True]


def test_the_server_stays_on_this_machine_unless_asked_and_says_who_can_reach_it(tmp_path):
    assert all(access.is_loopback(a) for a in ("localhost", "127.0.0.1", "127.3.2.1", "::1"))
    assert not any(access.is_loopback(a) for a in ("0.0.0.0", "192.168.1.10", "lab-pc"))
    assert access.exposure_warning("127.0.0.1", False, False) is None
    warning = access.exposure_warning("0.0.0.0", False, False)
    assert "anyone" in warning and "retune" in warning and "not encrypted" in warning
    assert "cannot change" in access.exposure_warning("0.0.0.0", True, True)
    # beyond this machine: TLS, or plain ws:// only when said on purpose
    refusal = access.listening_refusal("0.0.0.0", tls=False, insecure=False)
    assert "address='0.0.0.0' is not localhost" in refusal
    assert "tls_cert and tls_key" in refusal and "insecure:=true" in refusal
    assert "heli foxglove --insecure" in refusal
    assert access.listening_refusal("0.0.0.0", tls=True, insecure=False) is None
    assert access.listening_refusal("0.0.0.0", tls=False, insecure=True) is None
    assert access.listening_refusal("127.0.0.1", tls=False, insecure=False) is None
    app = list(access.APP_ORIGINS)
    assert access.origin_refusal([], app) is None   # a native client
    assert access.origin_refusal(["https://app.foxglove.dev"], app) is None
    assert "'https://evil.example' is not the Foxglove app's (https://app.foxglove.dev" in \
        access.origin_refusal(["https://evil.example"], app)
    with pytest.raises(access.AccessError, match="give both"):
        access.read_tls(str(tmp_path / "cert.pem"), "")
    with pytest.raises(access.AccessError, match="cannot read"):
        access.read_tls(str(tmp_path / "cert.pem"), str(tmp_path / "key.pem"))


def test_the_layout_file_is_the_generated_one_and_plots_fields_the_messages_have():
    from heli_bag import bagio
    from heli_plant.model import load_rig

    committed = (ROOT / "heli_foxglove" / "layouts" / "heli_lab.json").read_text()
    assert committed == layout.text(load_rig().params.v_max), (
        "regenerate it: python -m heli_foxglove.layout heli_foxglove/layouts/heli_lab.json")
    doc = json.loads(committed)
    store = bagio.project_typestore()
    script_fields = {"header", "v_f_cmd", "v_b_cmd", "v_max", "v_min"}
    plotted = [p["value"] for c in doc["configById"].values() for p in c.get("paths", [])]
    assert len(plotted) >= 20
    for path in plotted:
        topic, _, field = path.rpartition(".")
        if topic == layout.SCRIPT_TOPIC:
            assert field in script_fields, path
            continue
        fields = [name for name, _ in store.fielddefs[channels.KNOWN_TOPICS[topic]][1]]
        assert field in fields, f"{path}: {channels.KNOWN_TOPICS[topic]} has {fields}"
    for field in script_fields - {"header"}:
        assert f"{field}:" in doc["userNodes"]["heli-voltages"]["sourceCode"]
    assert f"const V_MAX = {load_rig().params.v_max!r};" in \
        doc["userNodes"]["heli-voltages"]["sourceCode"]


def test_heli_foxglove_hands_its_ros_args_to_the_bridge_as_rcl_reads_them():
    import argparse

    from heli_foxglove.bridge import FoxgloveBridge

    from heli_common.runtime import PrivateContext
    from heli_foxglove import command

    parser = argparse.ArgumentParser(prog="heli foxglove")
    command.add_arguments(parser)
    args = parser.parse_args(["--port", "0", "--ros-args", "-p", "take_period:=0.01",
                              "-p", "priority:=normal"])
    with PrivateContext(command.argv(args)) as ros:
        bridge = ros.add(FoxgloveBridge(context=ros.context), spin=False)
        try:
            assert bridge.get_parameter("take_period").value == 0.01
            assert bridge.get_parameter("priority").value == "normal"
            assert bridge.get_parameter("read_only").value is True  # heli foxglove's own
        finally:
            bridge.close()


def test_heli_foxglove_passes_its_flags_as_the_bridges_parameters():
    import argparse

    from heli_foxglove import command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    def pairs(*flags):
        argv = command.argv(parser.parse_args(list(flags)))
        return {argv[i + 1] for i, a in enumerate(argv) if a == "-p"}

    assert pairs("--port", "0", "--decimate", "measurement=5", "--decimate",
                 "/heli/voltages=2", "--use-sim-time") == {
        "port:=0", "address:=127.0.0.1", "read_only:=true", "use_sim_time:=true",
        "decimation.measurement:=5", "decimation.voltages:=2"}
    assert {"read_only:=false", "insecure:=true"} <= pairs("--allow-tuning", "--insecure")
    with pytest.raises(SystemExit, match="TOPIC=N"):
        command.decimation(["clock=2"])
    assert Path(command.layout_path()).read_text() == (
        ROOT / "heli_foxglove" / "layouts" / "heli_lab.json").read_text()
