"""Hardware bridge node: the real rig (Quanser Q8-USB through Quanser's Python HIL SDK) in
the simulator's place, on the same topics.

An I/O thread reads the encoders on a hardware-timed task at rate_hz, converts counts to
angles, derives rates with the rig's filtered derivative 50 s/(s + 50), writes the motor
voltages for the next sample and publishes Measurement k (seq k, stamp = sample time on
the node clock, v_f/v_b = what was written over the last sample). The executor only
takes /heli/voltages, and only those of the bridge's run (run_id) that answer one of its
samples of the last command_timeout (heli_plant.safety.FreshCommands), from the run's
first controller only (FirstController: one controller per run). The loop's delay,
sample to answer, goes out on /heli/loop_delay once a second and at shutdown
(heli_plant.loop_delay). Rig safety (heli_plant.safety.MotorGuard): 0 V until the first
command, after command_timeout without one, and latched after an encoder fault; 0 V and
HIL.close() at shutdown, on every stop signal (heli_common.runtime), on any error, and
when the node's construction fails once the board is open. Its safety parameters are
fixed for the run (heli_hardware.parameters.BRIDGE_FIXED); board_watchdog_off comes from
the rig file only. `board_type: emulated` swaps in the emulated board (simulated rig
with encoder counts, in real time) to try the whole stack without hardware.
"""

from __future__ import annotations

import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from heli_common import interfaces
from heli_common.parameters import ParameterError, accepted, refuse_fixed, refused
from heli_common.runs import declare_run_id, new_run_id, run_text
from heli_common.runtime import NodeExit, StopFlag, main_for, reader_nodes
from heli_hardware.board import BoardStopped, HilBoard, SdkMissing, error_text
from heli_hardware.hardware import HardwareRig, open_board, started_text, take_off
from heli_hardware.parameters import (
    BRIDGE_FIXED,
    board_config,
    declare_bridge_parameters,
    rig_file_watchdog_off,
    watchdog_off_refusal,
    watchdog_refusal,
)
from heli_msgs.msg import Measurement, Voltages
from heli_plant.clocking import GraphCounts, LoopLatency, StartGate, StartWait, Waiting
from heli_plant.encoder import Encoders
from heli_plant.loop_delay import LoopDelayPublisher
from heli_plant.model import RigConfigError, default_rig_file
from heli_plant.rig_parameter import declare_rig
from heli_plant.safety import (
    ANSWERING,
    OTHER_CONTROLLER,
    FreshCommands,
    MotorGuard,
    Verdict,
    mechanical_range,
)


class Bridge(Node):
    """The rig's board on heli's topics. `board`: an opened HilBoard to use instead of
    the one the parameters name (tests); the node then owns it and shuts it down."""

    #: Its topics drive the rig: heli_common.runtime warns on discovery beyond localhost.
    WARN_WIDE_DISCOVERY = True

    def __init__(self, *, context=None, stop: StopFlag | None = None, board: HilBoard | None = None,
                 **kwargs):
        super().__init__("bridge", context=context, **kwargs)
        self._stop = stop if stop is not None else StopFlag()
        rig = declare_rig(self)
        p = rig.params
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        rig_file = gp("rig_file") or str(default_rig_file())
        try:
            watchdog_off = rig_file_watchdog_off(gp("rig_file"))
        except RigConfigError as err:
            raise NodeExit(2, str(err)) from None
        declare_bridge_parameters(self, rig, watchdog_off)
        refusal = watchdog_off_refusal(gp("board_watchdog_off"), watchdog_off, rig_file)
        if refusal is not None:
            raise NodeExit(2, refusal)
        self.run_id = declare_run_id(self, "plant") or new_run_id()

        try:
            self.config = board_config(gp)
            self.encoders = Encoders.of_rig(rig, counts_per_rev=gp("counts_per_rev"),
                                            signs=gp("encoder_signs"),
                                            elevation_zero=gp("elevation_offset"))
            self.guard = MotorGuard(float(gp("v_max")), float(gp("command_timeout")),
                                    mechanical_range(rig, self.encoders,
                                                     float(gp("fault_margin"))),
                                    self.config.encoder_channels)
        except (ValueError, TypeError) as err:
            raise NodeExit(2, str(err)) from None
        refusal = watchdog_refusal(self.config, watchdog_off, rig_file)
        if refusal is not None:
            raise NodeExit(2, refusal)
        self.dt = 1.0 / self.config.rate_hz
        self.fresh = FreshCommands(self.run_id, self.dt, self.guard.command_timeout)
        self.latency = LoopLatency(self.dt)

        if board is None:
            try:
                board = open_board(self.config, rig, self.encoders,
                                   initial_state=gp("emulated.initial_state"),
                                   v_s0=gp("emulated.v_s0"), record_path=gp("emulated.record"))
            except (ValueError, SdkMissing) as err:
                raise NodeExit(2, str(err)) from None
            except RuntimeError as err:
                raise NodeExit(1, str(err)) from None
        self.board = board
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        try:
            self._start(gp, p.rate_filter_bandwidth)
        except NodeExit:
            raise  # said, and the board shut down, by _start_when_ready
        except BaseException as err:  # the runtime never gets a node to close: close here
            self._halt.set()
            if self._thread is not None:
                self._thread.join(timeout=1.0)
            problems = board.shutdown()
            raise NodeExit(1, f"bridge did not start: {error_text(err)}"
                           + (f"; while closing: {'; '.join(problems)}" if problems else "")
                           + "; motors at 0 V, board closed") from err

    def _start(self, gp, rate_filter_bandwidth: float) -> None:
        """Everything after the board opened: parameters, topics, the start rule (which
        starts the board's task and the I/O thread once the graph is ready)."""
        board = self.board
        self.rest_check = bool(gp("rest_check"))
        min_readers = int(gp("realtime_min_subscribers"))
        self.gate = StartGate(min_readers, min_readers > 0, float(gp("start_timeout")))
        self.wait = StartWait(self.gate, "realtime", time.monotonic(),
                              "the board's task never started, motors at 0 V")

        self.add_on_set_parameters_callback(self._check_parameters)
        log = self.get_logger()  # each kind from a line of its own: rclpy keys the level by it
        self._say = {ANSWERING: lambda text: log.info(text),
                     OTHER_CONTROLLER: lambda text: log.warn(text),
                     MotorGuard.FOLLOWING: lambda text: log.info(text),
                     MotorGuard.TIMED_OUT: lambda text: log.warn(text)}
        self.measurement_pub = self.create_publisher(Measurement, interfaces.MEASUREMENT,
                                                     interfaces.PUBLISH_QOS)
        self.voltage_sub = self.create_subscription(Voltages, interfaces.VOLTAGES,
                                                    self._on_voltages, interfaces.CONTROL_QOS)
        self.hardware = HardwareRig(board, self.encoders, self.guard, rate_filter_bandwidth,
                                    clock_ns=lambda: self.get_clock().now().nanoseconds)
        self.loop_delay = LoopDelayPublisher(self, self.run_id, self.latency,
                                             lambda: self.hardware.seq - 1)
        self.failure: BaseException | None = None
        self._gate_watch = None
        if not self._start_when_ready(at_init=True):
            self.get_logger().info(
                f"{self.config.board_type} board {self.config.identifier!r} open, motors at "
                f"0 V; its sample task starts once {min_readers} readers of "
                f"{interfaces.MEASUREMENT} and a publisher of {interfaces.VOLTAGES} have matched")
            self._gate_watch = self.create_timer(
                0.01, self._start_when_ready, clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- the start rule (the simulator's: heli_plant.clocking.StartGate) ----------------

    def _start_when_ready(self, at_init: bool = False) -> bool:
        """Start the board's sample task once the graph is ready; True once it runs."""
        if self._thread is not None:
            return True
        graph = GraphCounts(self.measurement_pub.get_subscription_count(),
                            self.voltage_sub.get_publisher_count(), 0, 0)
        waited, note = self.wait.look(
            graph, time.monotonic(), lambda: reader_nodes(self, interfaces.MEASUREMENT),
            interfaces.MEASUREMENT, interfaces.VOLTAGES, interfaces.STATE_TRUE)
        if waited is Waiting.WAITING:
            return False
        if self._gate_watch is not None:
            self._gate_watch.cancel()
            self.destroy_timer(self._gate_watch)
            self._gate_watch = None
        if waited is Waiting.TIMED_OUT:
            if note is not None:
                self._stop.fail(1, note.text)
            return False
        failed = take_off(self.board, self.config, self.encoders, self.rest_check)
        if failed is not None:
            if at_init:
                raise NodeExit(1, failed) from None
            self._stop.fail(1, failed)
            return False
        self._thread = threading.Thread(target=self._run, name="bridge-io", daemon=True)
        self._thread.start()
        self.get_logger().info(
            started_text(self.board, self.config, run_text(self.run_id))
            + f", graph ready after {self.wait.waited(time.monotonic()):.2f} s"
            + "; 0 V until voltages arrive")
        return True

    # -- parameters -------------------------------------------------------------------

    def _check_parameters(self, params: list[Parameter]):
        """The bridge changes no parameter live: its safety ones are refused here with
        the reason, the others are read-only."""
        try:
            refuse_fixed(params, BRIDGE_FIXED, lambda name: self.get_parameter(name).value)
        except ParameterError as err:
            return refused(str(err))
        return accepted()

    # -- commands (executor thread) -----------------------------------------------------

    def _on_voltages(self, msg: Voltages) -> None:
        newest = self.hardware.seq - 1  # the I/O thread's count: an int, read whole
        verdict, told = self.fresh.take(msg.run_id, msg.seq, newest, msg.controller)
        if told is not None:  # the run's controller, or another's first command (once)
            self._say[told.kind](told.text)
        if verdict is Verdict.OTHER:  # said once, when it came first
            return
        if verdict is not Verdict.TAKEN:
            self.get_logger().warn(self.fresh.dropped_message(
                verdict, msg.run_id, msg.seq, newest, self.guard.command_timeout),
                throttle_duration_sec=1.0)
            return
        self.latency.answered(msg.seq, time.monotonic_ns())
        if not self.guard.command(msg.v_s, msg.v_d, time.monotonic()):
            self.get_logger().warn(self.guard.refused_text(msg.seq, msg.v_s, msg.v_d),
                                   throttle_duration_sec=1.0)

    # -- the sample loop (I/O thread) ---------------------------------------------------

    def _run(self) -> None:
        log, msg = self.get_logger(), Measurement(run_id=self.run_id)
        try:
            while not self._halt.is_set():
                s = self.hardware.sample()
                if s.fault is not None:
                    log.error(s.fault.message)
                if s.state != s.previous_state:
                    note = self.guard.transition_note(s.previous_state, s.state)
                    if note is not None:
                        self._say[note.kind](note.text)
                msg.header.stamp = interfaces.stamp_from_nanoseconds(s.stamp_ns)
                msg.seq = s.seq
                msg.pitch, msg.elevation, msg.travel = s.angles
                msg.pitch_rate, msg.elevation_rate, msg.travel_rate = s.rates
                msg.v_f, msg.v_b = s.v_f, s.v_b
                self.latency.sent(s.seq, time.monotonic_ns())
                self.measurement_pub.publish(msg)
        except BoardStopped as err:  # the task stopped: by close(), or under the loop
            if not self._halt.is_set():
                self._lost(err)
        except BaseException as err:  # anything: motors off first, then tell the runtime
            self._lost(err)
        else:
            if not self._halt.is_set():  # cannot happen today; must not leave voltage on
                self._lost(RuntimeError("the sample loop ended"))

    def _lost(self, err: BaseException) -> None:
        """The sample loop ended on its own: 0 V now, and the node ends with status 1
        naming why (the runtime then closes the board)."""
        self.failure = err
        try:
            self.board.write(0.0, 0.0)
        except Exception:
            pass  # the board itself failed; close() still closes it
        if not self._halt.is_set():
            self._stop.fail(1, f"stopped at sample {self.hardware.seq}: "
                               f"{error_text(err)}; motors at 0 V, board closed")

    # -- shutdown -------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the sample loop, 0 V on both motors, stop the task, close the board.
        Runs at shutdown (SIGINT, SIGTERM, a failure), always before destroy_node;
        a second call does nothing."""
        if self.board.closed:
            return
        self._halt.set()
        thread = getattr(self, "_thread", None)
        if thread is not None and thread.is_alive():
            thread.join(timeout=max(0.2, 5 * self.dt))
            if thread.is_alive():
                self.board.stop_task()  # a blocked task_read_encoder returns
                thread.join(timeout=1.0)
        problems = self.board.shutdown()
        if hasattr(self, "loop_delay"):
            self.loop_delay.publish_last()
        if problems:
            raise RuntimeError("board shutdown: " + "; ".join(problems))
        held = (" (held there by the board's expired watchdog)"
                if self.board.watchdog_expired else "")
        self.get_logger().info(
            f"motors at 0 V{held}, board closed after {self.hardware.seq} samples; "
            f"{self.fresh.controllers.report()}")


def main(args=None) -> None:
    main_for(Bridge, args)


if __name__ == "__main__":
    main()
