"""Bad input refused, nothing lost. Every parameter callback (controller, observer,
simulator, teleop) driven through the real parameter path (node.set_parameters, the
callbacks the SetParameters service calls, and a few calls through the service from a
second node) with random arrays, NaN, Inf, wrong lengths and wrong types (hypothesis):
the node never crashes, never accepts a Q/R that is not semi-definite/definite nor an
unobservable measured set, and a refused change leaves the gains in force as they were
(the same design objects). Malformed params and scenario files give one clear line
naming the file, key and problem, and exit status 2: checked in this process (the
node's class as its executable runs it, `heli` through its main) and once per kind of
refusal as the process a user starts."""

from __future__ import annotations

import math
import os
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter

from heli_control.design import K_MAX

#: Bounded examples, no per-example deadline (a design can take a few ms, more on a
#: busy machine): each property stays well under a minute.
SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

# -- values a user (or a script) might send ---------------------------------------------

SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-300, 1e300,
                           -1e-12, 1.0, 90.0])
NUMBER = st.one_of(SPECIAL, st.floats(-1e3, 1e3), st.floats(allow_nan=True,
                                                             allow_infinity=True))
INT = st.integers(-2**40, 2**40)


def exact(sizes):
    """Float arrays of exactly one of these sizes."""
    return st.sampled_from(sizes).flatmap(lambda n: st.lists(NUMBER, min_size=n, max_size=n))


def arrays(sizes=(0, 1, 2, 3, 4, 5, 6, 9, 12, 18, 25, 36)):
    """Float arrays of sizes that matter (diagonals, full matrices, pole pairs) and any."""
    return st.one_of(exact(sizes), st.lists(NUMBER, max_size=40))


def any_value(array_sizes=(0, 1, 2, 3, 4, 5, 6, 9, 12, 18, 25, 36)):
    """A parameter value of any ROS type, or None (type NOT_SET: "undeclare it")."""
    return st.one_of(
        st.none(), st.booleans(), INT, NUMBER, st.text(max_size=12),
        arrays(array_sizes), st.lists(INT, max_size=30), st.lists(st.booleans(), max_size=8),
        st.lists(st.text(max_size=10), max_size=6))


def psd_matrix(n):
    """Symmetric matrices near the definiteness boundary: B B^T plus a shift of random
    sign, as the diagonal or row-major."""
    def build(args):
        entries, shift, diagonal = args
        B = np.array(entries, dtype=float).reshape(n, n)
        M = B @ B.T + shift * np.eye(n)
        return np.diag(M).tolist() if diagonal else M.ravel().tolist()
    return st.tuples(st.lists(st.floats(-10, 10), min_size=n * n, max_size=n * n),
                     st.sampled_from([0.0, 1e-9, -1e-9, -1e-3, 1.0, -5.0]),
                     st.booleans()).map(build)


def param(name, value) -> Parameter | None:
    """Parameter(name, value) as a client would send it; None when rclpy cannot type it
    (mixed lists), which no client can send either."""
    try:
        return Parameter(name, value=value)
    except (TypeError, ValueError, AttributeError):
        return None


def set_one(node, p: Parameter):
    """node.set_parameters([p]): the SetParameters service's path. rclpy raises nothing
    for a declared parameter; the result says whether it was taken."""
    [result] = node.set_parameters([p])
    return result


def value_of(node, name):
    v = node.get_parameter(name).value
    return list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v


def same(a, b) -> bool:
    """Parameter values equal, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


# -- the controller ---------------------------------------------------------------------

CONTROLLER_NAMES = ["Q", "R", "omega0", "zeta", "K_rp", "K_ep", "K_ei", "K_ed", "v_s0",
                    "mode", "anti_windup", "anti_windup_time", "state_source",
                    "estimate_timeout", "rig_file", "executor"]


def controller_value(name):
    if name == "Q":
        return st.one_of(any_value(), psd_matrix(3), psd_matrix(5))
    if name == "R":
        return st.one_of(any_value(), psd_matrix(2))
    if name in ("mode", "anti_windup", "state_source"):
        return st.one_of(any_value(), st.sampled_from(
            ["pd", "travel_rate", "lqr", "lqr_integral", "back_calculation", "none",
             "estimate", "measurement", "LQR", ""]))
    return any_value()


def check_controller_design(c) -> None:
    """The design in force is one the rules allow."""
    d = c.design
    assert c.law.gains.mode == d.mode
    assert all(math.isfinite(p.real) and p.real < 0 for p in d.poles), d.poles
    if d.lqr is not None:
        Q, R = d.lqr.Q, d.lqr.R
        # The weights as given (the design symmetrizes them: its Q would always pass).
        for name, M in (("Q", Q), ("R", R)):
            given = np.asarray(c.get_parameter(name).value, dtype=float)
            given = np.diag(given) if given.size == len(M) else given.reshape(M.shape)
            assert np.allclose(given, given.T, rtol=1e-9, atol=1e-12), (name, given)
        assert np.linalg.eigvalsh(Q).min() >= -1e-9 * max(1.0, np.abs(Q).max()), Q
        assert np.linalg.eigvalsh(R).min() > 0, R
        assert np.all(np.isfinite(d.lqr.K)) and np.all(np.isfinite(d.lqr.P))
        assert np.abs(d.lqr.K).max() <= K_MAX, d.lqr.K  # what a +-5 V rig can use
    for name in ("omega0", "zeta", "K_rp", "K_ep", "K_ei", "K_ed", "v_s0",
                 "anti_windup_time"):
        assert math.isfinite(float(getattr(d.config, name))), name
    from heli_control.design import v_s0_bounds
    lo, hi = v_s0_bounds(c.rig)
    assert lo <= d.config.v_s0 <= hi and d.V_s_star / 2 < c.rig.params.v_max, d.config.v_s0


@pytest.mark.parametrize("mode", ["lqr", "lqr_integral", "pd", "travel_rate"])
def test_the_controller_refuses_bad_gains_and_keeps_the_ones_in_force(context, mode):
    from heli_control.controller_node import Controller

    c = Controller(context=context, parameter_overrides=[Parameter("mode", value=mode)])
    baseline = [c.get_parameter(n) for n in CONTROLLER_NAMES
                if not c.describe_parameter(n).read_only]
    seen = {"accepted": 0, "refused": 0}

    @SETTINGS
    @given(st.lists(st.sampled_from(CONTROLLER_NAMES).flatmap(
        lambda n: st.tuples(st.just(n), controller_value(n))), min_size=1, max_size=3),
        st.booleans())
    def check(changes, atomically):
        params = [p for p in (param(n, v) for n, v in changes) if p is not None]
        if not params:
            return
        before = {n: value_of(c, n) for n in CONTROLLER_NAMES}
        design, gains = c.design, c.law.gains
        if atomically:
            results = [c.set_parameters_atomically(params)] * len(params)
        else:
            results = [set_one(c, p) for p in params]
        for n in CONTROLLER_NAMES:  # nothing undeclared, whatever was sent
            assert c.has_parameter(n), n
        if not any(r.successful for r in results):
            seen["refused"] += 1
            assert all(r.reason for r in results)
            assert c.design is design and c.law.gains is gains
            assert all(same(value_of(c, n), before[n]) for n in CONTROLLER_NAMES)
            return
        seen["accepted"] += 1
        check_controller_design(c)
        # What was taken is what is in force, and back to the lab's tuning.
        for p, r in zip(params, results):
            if r.successful and p.name in ("Q", "R"):
                in_force = getattr(c.design.config, p.name)
                assert [float(v) for v in p.value] == list(in_force)
        assert c.set_parameters_atomically(baseline).successful
    try:
        check()
    finally:
        c.destroy_node()
    print(f"\ncontroller {mode}: {seen}")
    assert seen["refused"] > 0 and seen["accepted"] > 0, seen


@pytest.mark.parametrize("mode", ["lqr", "lqr_integral"])
def test_gains_beyond_what_a_5_V_rig_can_use_are_refused_with_the_reason(context, mode):
    from heli_control.controller_node import Controller

    c = Controller(context=context, parameter_overrides=[Parameter("mode", value=mode)])
    try:
        design = c.design
        result = c.set_parameters([Parameter("R", value=[1e-9, 1e-9])])[0]
        assert not result.successful and c.design is design
        assert "R=[1e-09, 1e-09]" in result.reason and "raise R or lower Q" in result.reason
    finally:
        c.destroy_node()


def test_the_controller_never_takes_an_indefinite_Q_or_R(context):
    from heli_control.controller_node import Controller

    c = Controller(context=context, parameter_overrides=[Parameter("mode", value="lqr")])

    @SETTINGS
    @given(st.one_of(psd_matrix(3), exact((3, 9))), st.one_of(psd_matrix(2), exact((2, 4))))
    def check(Q, R):
        design = c.design
        result = c.set_parameters_atomically([Parameter("Q", value=Q),
                                              Parameter("R", value=R)])
        Qm = np.diag(Q) if len(Q) == 3 else np.array(Q).reshape(3, 3)
        Rm = np.diag(R) if len(R) == 2 else np.array(R).reshape(2, 2)
        finite = np.all(np.isfinite(Qm)) and np.all(np.isfinite(Rm))
        scale = max(1.0, np.abs(Qm).max()) if finite else 1.0
        q_ok = finite and np.allclose(Qm, Qm.T) and np.linalg.eigvalsh(
            (Qm + Qm.T) / 2).min() >= -1e-12 * scale
        r_ok = finite and np.allclose(Rm, Rm.T) and np.linalg.eigvalsh(
            (Rm + Rm.T) / 2).min() > 1e-12
        if result.successful:
            assert q_ok and r_ok, (Q, R)
            check_controller_design(c)
        else:
            assert c.design is design, result.reason
            assert ("Q" in result.reason) or ("R" in result.reason), result.reason
        # A well-scaled definite pair (the lab's range of weights, gains a +-5 V rig can
        # use: Q over R within 1e4) is taken.
        if q_ok and r_ok and max(np.abs(Qm).max(), np.abs(Rm).max()) <= 1e4 and min(
                np.linalg.eigvalsh(Qm).min(), np.linalg.eigvalsh(Rm).min()) >= 1e-3 and (
                np.abs(Qm).max() <= 1e4 * np.linalg.eigvalsh(Rm).min()):
            assert result.successful, (Q, R, result.reason)
    try:
        check()
    finally:
        c.destroy_node()


# -- the observer -------------------------------------------------------------------------

ANGLES = ["pitch", "elevation", "travel"]
OBSERVER_NAMES = ["measured", "fr", "spread", "poles", "pole_overrides", "controller_poles",
                  "initial_estimate", "v_s0", "sample_time", "rig_file", "method",
                  "process_noise", "input_noise", "measurement_noise", "time_varying",
                  "initial_covariance"]


def observer_value(name):
    if name == "measured":
        return st.one_of(any_value(), st.lists(st.sampled_from(
            ANGLES + ["yaw", "Pitch", ""]), max_size=4), st.permutations(ANGLES).flatmap(
                lambda a: st.integers(1, 3).map(lambda k: list(a[:k]))))
    if name in ("poles", "controller_poles"):
        pairs = st.lists(st.tuples(st.floats(-200, 5), st.floats(-50, 50)), min_size=1,
                         max_size=7).map(lambda ps: [v for re, im in ps
                                                     for v in ((re, im), (re, -im))[0]])
        return st.one_of(any_value(), pairs)
    if name == "method":
        return st.one_of(any_value(), st.sampled_from(["luenberger", "kalman", "ekf", ""]))
    return any_value()


def observable(measured) -> bool:
    """The lab's Part IV: the elevation and the travel must be measured (y = [p, e] has rank 4:
    travel never reaches p or e; travel alone never sees e)."""
    return {"elevation", "travel"} <= set(measured)


def check_observer(obs) -> None:
    o = obs.observer
    assert o is not None
    d = o.design
    assert set(d.measured) <= set(ANGLES) and observable(d.measured), d.measured
    assert d.rank == 6
    assert np.all(np.isfinite(o.M)) and np.max(np.abs(o.poles_z)) < 1.0
    assert all(p.real < 0 for p in np.asarray(d.poles, dtype=complex))


def test_the_observer_refuses_bad_designs_and_unobservable_sets_and_keeps_its_gain(context):
    from heli_estimator.estimator_node import Estimator

    from observer_lab import PART4_Q, as_pairs, lqr_integral_poles

    overrides = [Parameter("controller_poles", value=as_pairs(lqr_integral_poles(PART4_Q, 1.0)))]
    obs = Estimator(context=context, parameter_overrides=overrides)
    declared = [n for n in OBSERVER_NAMES if obs.has_parameter(n)]
    # Unset arrays (no value) are restored as empty ones: the same to the observer.
    baseline = [p if p.type_ != Parameter.Type.NOT_SET else Parameter(p.name, value=[])
                for p in (obs.get_parameter(n) for n in declared
                          if not obs.describe_parameter(n).read_only)]
    seen = {"accepted": 0, "refused": 0, "unobservable refused": 0}

    @SETTINGS
    @given(st.lists(st.sampled_from(declared).flatmap(
        lambda n: st.tuples(st.just(n), observer_value(n))), min_size=1, max_size=3),
        st.booleans())
    def check(changes, atomically):
        params = [p for p in (param(n, v) for n, v in changes) if p is not None]
        if not params:
            return
        before = {n: value_of(obs, n) for n in declared}
        observer = obs.observer
        if atomically:
            results = [obs.set_parameters_atomically(params)] * len(params)
        else:
            results = [set_one(obs, p) for p in params]
        for n in declared:  # nothing undeclared, whatever was sent
            assert obs.has_parameter(n), n
        for p, r in zip(params, results):
            if p.name == "measured" and r.successful:
                assert all(isinstance(m, str) for m in p.value) and observable(p.value), \
                    p.value
            # An atomic set is refused for its first bad member's reason: only a set
            # of this one change must give the observability reason.
            alone = not atomically or len(params) == 1
            if p.name == "measured" and not r.successful and alone \
                    and p.type_ == Parameter.Type.STRING_ARRAY \
                    and set(p.value) <= set(ANGLES) and not observable(p.value):
                seen["unobservable refused"] += 1
                assert "observable" in r.reason, r.reason
        if not any(r.successful for r in results):
            seen["refused"] += 1
            assert all(r.reason for r in results)
            assert obs.observer is observer
            assert all(same(value_of(obs, n), before[n]) for n in declared)
            return
        seen["accepted"] += 1
        check_observer(obs)
        assert obs.set_parameters_atomically(baseline).successful
    try:
        check()
    finally:
        obs.destroy_node()
    print(f"\nobserver: {seen}")
    assert seen["refused"] and seen["accepted"], seen  # every measured set: the next test


def test_every_observable_measured_set_is_taken_and_every_other_refused(context):
    from heli_estimator.estimator_node import Estimator

    from observer_lab import PART4_Q, as_pairs, lqr_integral_poles

    obs = Estimator(context=context, parameter_overrides=[Parameter(
        "controller_poles", value=as_pairs(lqr_integral_poles(PART4_Q, 1.0)))])
    try:
        for k in (1, 2, 3):
            from itertools import permutations
            for subset in permutations(ANGLES, k):
                observer = obs.observer
                r = set_one(obs, Parameter("measured", value=list(subset)))
                assert r.successful == observable(subset), (subset, r.reason)
                if r.successful:
                    check_observer(obs)
                    assert tuple(obs.observer.design.measured) == subset
                else:
                    assert obs.observer is observer and "not observable" in r.reason
    finally:
        obs.destroy_node()


# -- the simulator and the teleop ---------------------------------------------------------

SIM_NAMES = ["command_timeout", "lockstep_timeout", "lockstep_resend", "mode", "rate_hz",
             "initial_state", "noise_std", "v_s0", "substeps", "quantize"]
SIM_RANGES = {"lockstep_timeout": (0.01, 3600.0), "lockstep_resend": (0.001, 3600.0)}
#: Safety limits: fixed for the run, never taken live.
SIM_FIXED = {"command_timeout"}


def one_at_a_time(node, names, state, taken, close=None) -> None:
    """Any value for any of names, one parameter per call: the node keeps every
    parameter; a refusal gives a reason and leaves state() as it was; what is taken
    is checked by taken(name, value). The node is closed (close(), if given) and
    destroyed after."""
    @SETTINGS
    @given(st.sampled_from(names), any_value())
    def check(name, value):
        p = param(name, value)
        if p is None:
            return
        before = state()
        r = set_one(node, p)
        assert all(node.has_parameter(n) for n in names)
        if r.successful:
            taken(name, value)
        else:
            assert r.reason and state() == before
    try:
        check()
    finally:
        try:
            if close is not None:
                close()
        finally:
            node.destroy_node()


def test_the_simulator_refuses_bad_timeouts_and_keeps_its_own(context):
    from heli_plant.simulator import Simulator

    sim = Simulator(context=context)

    def taken(name, value):
        assert name not in SIM_FIXED, (name, value)
        lo, hi = SIM_RANGES[name]
        assert isinstance(value, float) and lo <= value <= hi, value
        assert getattr(sim, name) == value

    one_at_a_time(sim, SIM_NAMES, lambda: {n: getattr(sim, n) for n in {*SIM_RANGES, *SIM_FIXED}},
                  taken)


TELEOP_NAMES = ["dead_zone", "dead_zone_gain", "enable_button", "joy_timeout", "pitch.axis",
                "pitch.scale", "pitch.invert", "elevation_rate.scale", "v_s.offset",
                "v_s.scale", "v_d.axis", "mode"]


def test_the_teleop_refuses_bad_mappings_and_keeps_its_own(context):
    from heli_joystick.teleop import Teleop

    tele = Teleop(context=context)

    def taken(name, value):
        s = tele.shaping
        assert 0.0 <= s.dead_zone < 1.0 and s.gain > 0 and math.isfinite(s.gain)
        assert tele.joy_timeout > 0 and math.isfinite(tele.joy_timeout)
        assert math.isfinite(tele.manual.v_s_offset)

    one_at_a_time(tele, TELEOP_NAMES, lambda: (tele.shaping, tele.reference_mapping,
                                               tele.manual, tele.joy_timeout), taken)


def test_bad_values_through_the_parameter_service_are_refused_and_the_node_keeps_answering(
        context, executor):
    import rclpy
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from heli_control.controller_node import Controller

    from graph import spin_until

    c = Controller(context=context, parameter_overrides=[Parameter("mode", value="lqr_integral")])
    client_node = rclpy.create_node("bad_client", context=context)
    executor.add_node(c)
    executor.add_node(client_node)
    client = client_node.create_client(SetParameters, "/controller/set_parameters")
    assert spin_until(executor, client.service_is_ready, 10.0)

    def call(*msgs):
        req = SetParameters.Request(parameters=list(msgs))
        future = client.call_async(req)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), "the controller stopped answering"
        return future.result().results

    def msg(name, **value):
        return ParameterMsg(name=name, value=ParameterValue(**value))

    T = ParameterType
    design = c.design
    bad = [
        msg("Q", type=T.PARAMETER_DOUBLE_ARRAY,
            double_array_value=[90.0, math.nan, 90.0, 1.0, 1.0]),
        msg("Q", type=T.PARAMETER_DOUBLE_ARRAY, double_array_value=[90.0, -25.0, 90.0, 50.0, 40.0]),
        msg("Q", type=T.PARAMETER_DOUBLE_ARRAY, double_array_value=[math.inf] * 25),
        msg("Q", type=T.PARAMETER_STRING, string_value="90 25 90 50 40"),
        msg("Q", type=T.PARAMETER_NOT_SET),
        msg("R", type=T.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.0, 2.0, 3.0, 1.0]),
        msg("R", type=T.PARAMETER_BYTE_ARRAY, byte_array_value=[b"\x01", b"\x02"]),
        msg("omega0", type=T.PARAMETER_BOOL, bool_value=True),
        msg("mode", type=T.PARAMETER_INTEGER, integer_value=3),
        msg("anti_windup_time", type=T.PARAMETER_DOUBLE, double_value=-math.inf),
        msg("estimate_timeout", type=T.PARAMETER_DOUBLE, double_value=math.nan),
        msg("state_source", type=T.PARAMETER_STRING, string_value="estimate"),
    ]
    results = call(*bad)
    assert [r.successful for r in results] == [False] * len(bad), \
        [(m.name, r.reason) for m, r in zip(bad, results) if r.successful]
    assert all(r.reason for r in results)
    assert c.design is design
    assert all(c.has_parameter(m.name) for m in bad)
    # and a good change still goes through afterwards
    [ok] = call(msg("Q", type=T.PARAMETER_DOUBLE_ARRAY,
                    double_array_value=[20.0, 25.0, 90.0, 30.0, 40.0]))
    assert ok.successful, ok.reason
    assert c.design is not design and np.allclose(np.diag(c.design.lqr.Q), [20, 25, 90, 30, 40])


# -- malformed params and scenario files ---------------------------------------------------
#
# A refusal at start is checked in this process (the node class made as its executable
# makes it, the `heli` verb through heli_bringup.cli.main), and once per kind of refusal
# as the process a user starts.

def run(*argv, timeout=60):
    env = dict(os.environ, HELI_CONFIG_PATH="")
    return subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout,
                          env=env)


def the_line(status: int, err: str) -> str:
    """The error: exit status 2 and one line on stderr, no traceback."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert status == 2, (status, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def one_line(proc) -> str:
    """The error of a process: exit status 2 and one line on stderr, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    return the_line(proc.returncode, proc.stderr)


def node(package, executable, *ros_args):
    from heli_bringup.processes import executable_path
    return run(str(executable_path(package, executable)), "--ros-args", *ros_args)


#: The class each node executable runs (its main() is heli_common.runtime.main_for(cls)).
NODE_CLASSES = {("heli_control", "controller"): ("heli_control.controller_node", "Controller"),
                ("heli_plant", "sim"): ("heli_plant.simulator", "Simulator"),
                ("heli_estimator", "estimator"): ("heli_estimator.estimator_node", "Estimator"),
                ("heli_joystick", "reference"): ("heli_joystick.reference",
                                                 "ScriptedReference")}


@pytest.fixture
def start(monkeypatch, capfd):
    """start(package, executable, *ros_args) -> (exit status, stderr): the executable's
    main() on `--ros-args ros_args`, in this process (heli_common.runtime.run_nodes, as
    its argv[0]), its node stopped as soon as it is made: a refusal at start comes from
    its constructor, and a node that is not refused ends with status 0."""
    import importlib
    import signal
    import sys

    from heli_bringup.processes import executable_path
    from heli_common.entry import STOP_SIGNALS
    from heli_common.runtime import run_nodes

    handlers = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}

    def started(package, executable, *ros_args):
        module, name = NODE_CLASSES[(package, executable)]
        cls = getattr(importlib.import_module(module), name)

        def made(context, stop):
            node = cls(context=context, stop=stop)
            stop.set()
            return node
        argv = [str(executable_path(package, executable)), "--ros-args", *ros_args]
        monkeypatch.setattr(sys, "argv", argv)
        capfd.readouterr()
        try:
            status = run_nodes([made], argv)
        finally:
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
        return status, capfd.readouterr().err
    return started


@pytest.fixture
def heli(monkeypatch, capfd):
    """heli(*argv) -> (exit status, stdout, stderr): the `heli` command in this process
    (heli_bringup.cli.main), with no HELI_CONFIG_PATH."""
    from heli_bringup.cli import main

    monkeypatch.setenv("HELI_CONFIG_PATH", "")

    def command(*argv):
        capfd.readouterr()
        status = main([str(a) for a in argv])
        out, err = capfd.readouterr()
        return status, out, err
    return command


MALFORMED = "controller:\n  ros__parameters:\n    mode: [lqr\n"
SCENARIO = ("heli_scenario:\n  ros__parameters:\n    nodes: {nodes}\n    duration: {duration}\n")


def not_yaml_named(line: str, who: str, bad) -> None:
    assert line.startswith(who + ":") and str(bad) in line and "not valid YAML" in line \
        and "line 3" in line, line


def test_a_params_file_that_is_not_yaml_is_named_with_its_line(tmp_path, start, heli):
    bad = tmp_path / "broken.yaml"
    bad.write_text(MALFORMED)
    for verb in ("up", "design"):
        status, _, err = heli(verb, bad)
        not_yaml_named(the_line(status, err), f"heli {verb}", bad)
    not_yaml_named(the_line(*start("heli_control", "controller", "--params-file", str(bad))),
                   "controller", bad)


def test_a_node_process_given_a_params_file_that_is_not_yaml_names_its_line(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text(MALFORMED)
    not_yaml_named(one_line(node("heli_plant", "sim", "--params-file", str(bad))), "sim", bad)


BAD_SCENARIOS = [
    ("heli_plant/sim", "1.0", "heli_scenario.nodes must be a list"),
    ("[heli_plant/sim]", "long", "heli_scenario.duration='long' must be a number"),
    ("[heli_plant/sim]", "-1", "heli_scenario.duration=-1 must be a number > 0"),
    ("[heli_plant/sim, heli_bringup/nosuch]", "1.0",
     "heli_scenario.nodes entry 'heli_bringup/nosuch': no executable 'nosuch'"),
    ("[heli_plant/sim, nosuch_pkg/sim2]", "1.0", "package 'nosuch_pkg' not found"),
    ("[heli_plant]", "1.0", "entry 'heli_plant' must be 'package/executable'"),
    ("[heli_plant/sim, heli_plant/sim]", "1.0", "has a node name twice"),
]


@pytest.mark.parametrize("nodes, duration, words", BAD_SCENARIOS)
def test_heli_up_refuses_a_bad_scenario_before_starting_anything(tmp_path, heli, nodes,
                                                                 duration, words):
    bad = tmp_path / "scenario.yaml"
    bad.write_text(SCENARIO.format(nodes=nodes, duration=duration))
    status, out, err = heli("up", bad)
    line = the_line(status, err)
    assert line.startswith("heli up: ") and str(bad) in line and words in line, line
    assert "[heli up]" not in out  # nothing was started


def test_the_heli_up_process_refuses_a_bad_scenario_before_starting_anything(tmp_path):
    nodes, duration, words = BAD_SCENARIOS[0]
    bad = tmp_path / "scenario.yaml"
    bad.write_text(SCENARIO.format(nodes=nodes, duration=duration))
    proc = run("heli", "up", str(bad))
    line = one_line(proc)
    assert line.startswith("heli up: ") and str(bad) in line and words in line, line
    assert "[heli up]" not in proc.stdout  # nothing was started


def test_heli_up_refuses_a_malformed_profile_before_starting_anything(tmp_path, heli):
    bad = tmp_path / "scenario.yaml"
    bad.write_text(SCENARIO.format(nodes="[heli_plant/sim, heli_joystick/reference]",
                                   duration="1.0")
                   + "reference:\n  ros__parameters:\n"
                     "    profile: ['pitch step 1 2 0.1', 'elevation_rate step 7.0 nine 0.5']\n")
    status, out, err = heli("up", bad)
    line = the_line(status, err)
    assert status == 2 and line.startswith("heli up: ") and str(bad) in line, line
    assert "reference.profile: profile[1] 'elevation_rate step 7.0 nine 0.5': t_end='nine'" \
        in line, line
    assert "[heli up]" not in out  # nothing was started


WRONG_VALUES = [
    ("controller:\n  ros__parameters:\n    omega0: fast\n",
     "refused configuration: omega0='fast' must be a number"),
    ("controller:\n  ros__parameters:\n    Q: ninety\n", "Q='ninety' must be an array"),
    ("controller:\n  ros__parameters:\n    mode: hover\n", "mode='hover' must be one of"),
    ("sim:\n  ros__parameters:\n    command_timeout: soon\n",
     "parameter 'command_timeout' to 'soon' of type 'STRING', expecting type 'DOUBLE'"),
    ("sim:\n  ros__parameters:\n    command_timeout: 100.0\n",
     "command_timeout out of range"),
    ("estimator:\n  ros__parameters:\n    measured: [pitch, elevation]\n",
     "is not observable: rank 4 of 6"),
    ("reference:\n  ros__parameters:\n    profile: ['elevation_rate stepp 7 9 0.5']\n",
     "profile[0] 'elevation_rate stepp 7 9 0.5': kind 'stepp' must be one of"),
    ("reference:\n  ros__parameters:\n    profile: ['elevation_rate step 9 7 0.5']\n",
     "profile[0]"),
]
#: The node each params file section is for.
SECTION_NODES = {"controller": ("heli_control", "controller"), "sim": ("heli_plant", "sim"),
                 "estimator": ("heli_estimator", "estimator"),
                 "reference": ("heli_joystick", "reference")}


@pytest.mark.parametrize("section, words", WRONG_VALUES)
def test_a_node_started_with_a_wrong_value_says_which_and_exits_2(tmp_path, start, section,
                                                                  words):
    name = section.split(":")[0]
    f = tmp_path / "params.yaml"
    f.write_text(section)
    line = the_line(*start(*SECTION_NODES[name], "--params-file", str(f)))
    assert line.startswith(f"{name}: ") and words in line, line


def test_a_node_process_started_with_a_wrong_value_says_which_and_exits_2(tmp_path):
    section, words = WRONG_VALUES[3]  # rclpy's refusal of the type, as the runtime words it
    f = tmp_path / "params.yaml"
    f.write_text(section)
    line = one_line(node(*SECTION_NODES["sim"], "--params-file", str(f)))
    assert line.startswith("sim: ") and words in line, line


BAD_RIGS = [
    ("rig:\n  g: [1\n", "not valid YAML"),
    ("rig:\n  g: heavy\n", "rig value g='heavy' must be a finite number > 0"),
    ("rig:\n  m_c: -1.92\n", "rig value m_c=-1.92 must be a finite number > 0"),
    ("something_else: 1\n", "needs a mapping 'rig:'"),
]


@pytest.mark.parametrize("rig, words", BAD_RIGS)
def test_a_bad_rig_file_is_named_by_every_node_and_by_heli_design(tmp_path, start, heli,
                                                                  rig, words):
    f = tmp_path / "rig.yaml"
    f.write_text(rig)
    design = tmp_path / "design.yaml"
    design.write_text(f"controller:\n  ros__parameters:\n    rig_file: {f}\n")
    status, _, err = heli("design", design)
    refusals = [(status, err)] + [start(*kind, "-p", f"rig_file:={f}") for kind in (
        ("heli_plant", "sim"), ("heli_control", "controller"), ("heli_estimator", "estimator"))]
    for status, err in refusals:
        line = the_line(status, err)
        assert str(f) in line and words in line, line


def test_a_node_process_given_a_bad_rig_file_names_it(tmp_path):
    rig, words = BAD_RIGS[1]
    f = tmp_path / "rig.yaml"
    f.write_text(rig)
    line = one_line(node("heli_plant", "sim", "-p", f"rig_file:={f}"))
    assert str(f) in line and words in line, line


# -- the bridge's and the recorder's parameters ----------------------------------------

#: The bridge's parameters a rig file or -p sets at start, besides the board itself.
BRIDGE_START = ["encoder_channels", "counts_per_rev", "encoder_signs", "elevation_offset",
                "analog_channels", "rate_hz", "v_max", "command_timeout", "fault_margin",
                "reset_encoders", "board_watchdog", "watchdog_digital_channels",
                "emulated.initial_state", "emulated.v_s0"]
#: What rclpy raises for a start value of the wrong type, outside its declared range or
#: with no value (heli_common.runtime turns each into a refusal at start, status 2).
START_REFUSALS = ("InvalidParameterTypeException", "InvalidParameterValueException",
                  "ParameterUninitializedException")


def started_or_refused_by_name(make, name, value):
    """make([p]) with p = Parameter(name, value): a node that runs, or a refusal at start
    that names the parameter (NodeExit status 2, or rclpy's type/range refusal, which
    heli_common.runtime turns into one). Any other exception fails. The node, if any."""
    from heli_common.runtime import NodeExit

    p = param(name, value)
    if p is None:
        return None
    try:
        return make([p])
    except NodeExit as err:
        assert err.status == 2 and err.message, (name, value)
        return None
    except Exception as err:
        assert type(err).__name__ in START_REFUSALS, (name, value, repr(err))
        assert name in str(err), (name, value, str(err))
        return None


def test_the_bridge_starts_on_any_good_parameter_or_refuses_it_and_leaves_0_V(context):
    """Any value for any start parameter of the bridge on the emulated board: it runs and
    closes at 0 V with the board closed, or it is refused at start naming the value;
    never another exception, never a board left open and driven."""
    from heli_hardware.bridge import Bridge

    def make(extra):
        return Bridge(context=context, parameter_overrides=[
            Parameter("board_type", value="emulated"), *extra])

    @settings(max_examples=60, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.sampled_from(BRIDGE_START), any_value())
    def check(name, value):
        bridge = started_or_refused_by_name(make, name, value)
        if bridge is None:
            return
        try:
            card = bridge.board.card
        finally:
            bridge.close()
            bridge.destroy_node()
        assert card.closed and card.last_analog == [0.0, 0.0], (name, value)

    check()


def test_the_bridge_takes_no_safety_limit_live_and_keeps_its_own(context):
    from heli_hardware.bridge import Bridge

    bridge = Bridge(context=context, parameter_overrides=[
        Parameter("board_type", value="emulated")])

    in_force = {name: bridge.get_parameter(name).value
                for name in ("command_timeout", "board_watchdog", "board_watchdog_off")}

    def taken(name, value):  # only the value in force, sent back unchanged
        assert value == in_force[name], f"{name}={value!r} taken live"

    one_at_a_time(bridge, ["command_timeout", "board_watchdog", "board_watchdog_off"],
                  lambda: (bridge.guard.command_timeout, bridge.fresh.window,
                           bridge.config.watchdog_timeout), taken, close=bridge.close)


RECORDER_START = ["storage", "topics", "checkpoint_period", "discovery_period",
                  "take_period"]


def test_the_recorder_starts_on_any_good_parameter_or_refuses_it_by_name(tmp_path, context):
    """Any value for any start parameter of the recorder (its output always a fresh
    directory here): it records to a bag that reads, or it is refused at start naming
    the value, writing nothing."""
    from heli_bag import bagio
    from heli_record.recorder import Recorder

    made = iter(range(10**6))

    @settings(max_examples=60, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.sampled_from(RECORDER_START), any_value())
    def check(name, value):
        out = tmp_path / f"bag{next(made)}"

        def make(extra):
            return Recorder(context=context, parameter_overrides=[
                Parameter("output", value=str(out)), *extra])

        rec = started_or_refused_by_name(make, name, value)
        if rec is None:
            assert not out.exists() or not any(out.iterdir()), (name, value)
            return
        try:
            rec.close()
        finally:
            rec.destroy_node()
        bagio.read_bag(out)  # closed, and it reads

    check()
