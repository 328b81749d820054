"""`heli doctor`: each check says what it found and gives the fix when something is off;
the exit status says whether something would stop a lab run. Each check is made to
fail here on purpose."""

import fcntl
import os
import subprocess

from heli_doctor import doctor as d


def test_a_discovery_range_ros_refuses_or_a_bad_domain_fails_and_a_subnet_warns():
    assert d.check_discovery({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}).status == d.OK
    bad = d.check_discovery({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LAN"})
    assert bad.status == d.FAIL and "'LAN'" in bad.found and "LOCALHOST" in bad.fix
    assert d.check_discovery({"ROS_DOMAIN_ID": "x7"}).status == d.FAIL
    wide = d.check_discovery({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "3"})
    assert wide.status == d.WARN and "domain 3" in wide.found and "command it" in wide.found


def test_another_heli_graph_on_the_domain_fails_other_nodes_warn():
    assert d.check_graph(lambda: []).status == d.OK
    other = d.check_graph(lambda: ["talker"])
    assert other.status == d.WARN and "talker" in other.found
    heli = d.check_graph(lambda: ["talker", "controller", "sim"])
    assert heli.status == d.FAIL and "controller" in heli.found and "ROS_DOMAIN_ID" in heli.fix


def test_a_transport_setting_the_rmw_ignores_on_localhost_warns():
    plain = d.check_transport({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert plain.status == d.OK and "shared memory" in plain.found
    ignored = d.check_transport({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                                 "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})
    assert ignored.status == d.WARN and "UDPv4 is not read" in ignored.found
    assert "unset FASTDDS_BUILTIN_TRANSPORTS" in ignored.fix
    # read where the rmw leaves the transports to Fast DDS, and no concern of another rmw
    subnet = d.check_transport({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                                "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"})
    assert subnet.status == d.OK and "UDPv4" in subnet.found
    assert d.check_transport({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}).status == d.OK


def test_shared_memory_files_of_dead_processes_are_found_and_only_they_removed(tmp_path):
    dead = ["fastrtps_0123456789abcdef", "fastrtps_0123456789abcdef_el",
            "fastrtps_port7411", "fastrtps_port7411_el", "sem.fastrtps_port7411_mutex"]
    live = ["fastrtps_fedcba9876543210", "fastrtps_fedcba9876543210_el"]
    for name in dead + live + ["unrelated"]:
        (tmp_path / name).write_bytes(b"")
    holder = open(tmp_path / live[1], "ab")  # a living owner keeps its lock file locked
    fcntl.flock(holder, fcntl.LOCK_EX)
    try:
        stale = {p.name for p in d.stale_shm_files(tmp_path)}
        assert stale == set(dead)
        found = d.check_shm(tmp_path)
        assert found.status == d.WARN and "5 Fast DDS files" in found.found
        assert "--clean-shm" in found.fix
        cleaned = d.check_shm(tmp_path, clean=True)
        assert cleaned.status == d.OK and "removed 5" in cleaned.found
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(live + ["unrelated"])
    finally:
        holder.close()
    assert d.check_shm(tmp_path / "none").status == d.OK


def test_a_powersave_governor_or_a_single_cpu_warns(tmp_path):
    for c in (0, 1):
        (tmp_path / f"cpu{c}/cpufreq").mkdir(parents=True)
        (tmp_path / f"cpu{c}/cpufreq/scaling_governor").write_text("performance\n")
    assert d.check_cpus({0, 1}, tmp_path).status == d.OK
    (tmp_path / "cpu1/cpufreq/scaling_governor").write_text("powersave\n")
    slow = d.check_cpus({0, 1}, tmp_path)
    assert slow.status == d.WARN and "cpupower" in slow.fix and "[1]" in slow.fix
    assert d.check_cpus({0}, tmp_path / "none").status == d.WARN


def test_no_realtime_permission_warns_with_the_limits_to_set():
    assert d.check_realtime((95, 95), euid=1000).status == d.OK
    none = d.check_realtime((0, 0), euid=1000)
    assert none.status == d.WARN and "rtprio" in none.fix and "limits.conf" in none.fix


def test_a_calibration_loop_that_misses_deadlines_fails_and_one_that_does_not_run_fails():
    def ring(pct):
        return lambda: {"ring_500hz_deadline_met_pct": pct, "ring_500hz_latency_p50_ms": 0.8,
                        "ring_500hz_latency_p99_ms": 1.2}
    assert d.check_ring(ring(99.98)).status == d.OK
    assert d.check_ring(ring(99.0)).status == d.WARN
    slow = d.check_ring(ring(50.0))
    assert slow.status == d.FAIL and "50.00 %" in slow.found

    def broken():
        raise RuntimeError("the relays did not appear")
    assert d.check_ring(broken).status == d.FAIL

    def refused():
        raise RuntimeError("rcl_init failed: bad range")
    assert d.check_graph(refused).status == d.FAIL


def test_the_rig_sdk_missing_warns_and_fails_when_a_board_is_asked_for():
    absent = lambda name: None  # noqa: E731
    assert d.check_quanser(None, absent).status == d.WARN
    asked = d.check_quanser("q8_usb:0", absent)
    assert asked.status == d.FAIL and "docs/real-rig.md" in asked.fix


def test_no_joystick_or_no_permission_warns(tmp_path):
    assert d.check_joysticks(tmp_path).status == d.WARN
    (tmp_path / "js0").write_bytes(b"")
    assert d.check_joysticks(tmp_path).status == d.OK


def test_no_display_or_missing_qt_libraries_warn_and_name_the_package():
    assert d.check_display({}).status == d.WARN
    everything = lambda lib: f"lib{lib}.so"  # noqa: E731
    assert d.check_display({"DISPLAY": ":0"}, everything).status == d.OK
    no_cursor = lambda lib: None if lib == "xcb-cursor" else f"lib{lib}.so"  # noqa: E731
    missing = d.check_display({"DISPLAY": ":0"}, no_cursor)
    assert missing.status == d.WARN and "libxcb-cursor0" in missing.fix


def test_heli_doctor_prints_every_check_and_fails_on_a_refused_range():
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LAN")
    out = subprocess.run(["heli", "doctor", "--no-ring"], capture_output=True, text=True,
                         env=env, timeout=60)
    assert out.returncode == 1, out.stdout + out.stderr
    for name in ("discovery", "graph", "transport", "shared memory", "cpus", "realtime",
                 "rig", "joystick", "display"):
        assert name in out.stdout
    assert "discovery" in out.stdout.splitlines()[-1]  # named among what stops a run


def test_heli_doctor_json_holds_every_check_with_what_it_found():
    import json

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LAN")
    out = subprocess.run(["heli", "doctor", "--no-ring", "--json"], capture_output=True,
                         text=True, env=env, timeout=60)
    assert out.returncode == 1, out.stdout + out.stderr
    report = json.loads(out.stdout)
    checks = {c["name"]: c for c in report["checks"]}
    assert report["failed"] == ["discovery"]
    assert checks["discovery"]["status"] == "FAIL" and "'LAN'" in checks["discovery"]["found"]
    assert checks["cpus"]["found"].startswith(f"{len(os.sched_getaffinity(0))} CPU(s)")
    assert "calibration loop" not in checks and "display" in checks  # --no-ring
