"""Foxglove bridge node: every heli topic as a Foxglove WebSocket channel (foxglove-sdk).

Each channel has its ros2msg schema and CDR encoding; only with read_only:=false are the
controller's and estimator's parameters offered (the protocol's parameters capability). A
topic is read only while a client is subscribed to it (SCOPE_QOS, the status topics
transient-local), raw, taken in batches every `take_period` on a second node no executor
spins, and forwarded at full rate or one in `decimation.<topic>`. Each message is logged
with its receive time on the node's clock, as the recorder stamps a bag. The process runs
below the loop's priority (`priority`). Clients reach the SDK's server through a gate
(heli_foxglove.gate) on `address` (localhost by default) that refuses a web page other than
the Foxglove app's and serves TLS when `tls_cert` and `tls_key` are given; another address
than localhost is refused without TLS unless `insecure`.
"""

from __future__ import annotations

import threading

import foxglove
from foxglove.websocket import Capability, ServerListener, StatusLevel
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from heli_bag import bagio
from heli_common import interfaces
from heli_common.parameters import descriptor
from heli_common.priority import POLICIES, run_below_the_loop
from heli_common.runtime import NodeExit, StopFlag, main_for, taking
from heli_foxglove import channels
from heli_foxglove.access import (
    APP_ORIGINS,
    AccessError,
    exposure_warning,
    listening_refusal,
    tls_context,
)
from heli_foxglove.gate import Gate
from heli_foxglove.tuning import Tuning

READERS_NODE = "_foxglove_readers"


class FoxgloveBridge(Node):
    def __init__(self, *, context=None, stop: StopFlag | None = None, **kwargs):
        super().__init__("foxglove", context=context, **kwargs)
        self._stop = stop or StopFlag()
        d = descriptor
        self.declare_parameter("address", "127.0.0.1", d(
            "Address to listen on; another than localhost lets anyone on that network "
            "watch and retune the rig", read_only=True))
        self.declare_parameter("port", 8765, d(
            "TCP port of the WebSocket server; 0: any free port (logged)", 0, 65535,
            integer=True, read_only=True))
        self.declare_parameter("tls_cert", "", d(
            "PEM certificate file: serve wss:// (with tls_key); empty: plain ws://",
            read_only=True))
        self.declare_parameter("tls_key", "", d(
            "PEM PKCS#8 private key file of tls_cert", read_only=True))
        self.declare_parameter("insecure", False, d(
            "Serve an address other than localhost without TLS (plain ws://)",
            read_only=True))
        self.declare_parameter("allowed_origins", list(APP_ORIGINS), d(
            "Web origins whose pages may connect (the Foxglove app's); a client that sends "
            "no Origin (not a browser) always may", read_only=True))
        self.declare_parameter("read_only", True, d(
            "Viewers only: no parameters capability, every change refused; false lets "
            "clients retune the controller and estimator", read_only=True))
        self.declare_parameter("nodes", ["controller", "estimator"], d(
            "Nodes whose parameters clients read and set", read_only=True))
        self.declare_parameter("take_period", 0.02, d(
            "Wall-clock seconds between takes of what the readers hold", 0.002, 0.5,
            read_only=True))
        for name in channels.DECIMATED:
            self.declare_parameter(f"decimation.{name}", 1, d(
                f"Forward one in N messages of {channels.DECIMATED[name]} (1: all)",
                1, 1000, integer=True))
        self.declare_parameter("priority", "batch", d(
            "CPU priority of this process below the loop's: batch (SCHED_BATCH, nice 10), "
            "idle (SCHED_IDLE) or normal", read_only=True, constraints=" | ".join(POLICIES)))
        self.declare_parameter("executor", "events", d(
            "events | single_threaded (read from the command line at start)", read_only=True))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        try:  # before the server starts its threads: they inherit it
            self.priority = run_below_the_loop(gp("priority"))
        except ValueError as err:
            raise NodeExit(2, str(err)) from None

        self.decimators = {topic: channels.Decimator(gp(f"decimation.{name}"))
                           for name, topic in channels.DECIMATED.items()}
        self.add_post_set_parameters_callback(self._changed)
        self.typestore = bagio.project_typestore()
        self.foxglove_context = foxglove.Context()
        self.channels: dict[str, foxglove.Channel] = {}
        self.types: dict[str, str] = {}
        self._lock = threading.Lock()
        self._watchers: dict[str, int] = {}     # topic: clients subscribed
        self.readers: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self._readers = Node(READERS_NODE, context=context, start_parameter_services=False,
                             use_global_arguments=False, enable_rosout=False)
        self.tuning = Tuning(self, gp("nodes"), read_only=gp("read_only"))
        for topic, msgtype in channels.KNOWN_TOPICS.items():
            self._offer(topic, msgtype)
        try:
            tls = tls_context(gp("tls_cert"), gp("tls_key"))
        except AccessError as err:
            raise NodeExit(2, str(err)) from None
        refusal = listening_refusal(gp("address"), tls is not None, gp("insecure"))
        if refusal:
            raise NodeExit(2, refusal)
        self.server = self._serve(gp("address"), gp("port"), tls, list(gp("allowed_origins")))
        self.tuning.report = lambda key, message: self.server.publish_status(
            message, StatusLevel.Error, key)
        self.tuning.clear = lambda key: self.server.remove_status([key])
        from rcl_interfaces.msg import ParameterEvent
        if not self.tuning.read_only:   # viewers get no parameters at all
            self.create_subscription(ParameterEvent, interfaces.PARAMETER_EVENTS,
                                     self._on_event, 100)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery = self.create_timer(1.0, self._discover, clock=wall)
        self._taker = self.create_timer(gp("take_period"), self._take_all, clock=wall)

    # -- server ---------------------------------------------------------------------

    def _serve(self, address: str, port: int, tls, allowed: list[str]):
        """The SDK's server on a free loopback port, and the gate on address:port."""
        capabilities = [] if self.tuning.read_only else [Capability.Parameters]
        try:
            server = foxglove.start_server(
                name="heli", host="127.0.0.1", port=0, capabilities=capabilities,
                server_listener=_Listener(self), context=self.foxglove_context)
        except Exception as err:  # the SDK raises its own error
            raise NodeExit(2, f"cannot start the Foxglove server: {err}") from None
        log = self.get_logger()
        try:
            self.gate = Gate(address, port, server.port, allowed, tls=tls, refused=lambda why:
                             log.warn(f"refused a connection: {why}", throttle_duration_sec=5.0))
        except OSError as err:
            server.stop()
            raise NodeExit(2, f"cannot listen on {address}:{port}: {err.strerror}") from None
        scheme = "wss" if tls else "ws"
        host = f"[{address}]" if ":" in address else address   # an IPv6 address
        self.url = f"{scheme}://{host}:{self.gate.port}"
        log.info(f"Foxglove WebSocket server on {self.url} (in the Foxglove app: Open "
                 "connection, Foxglove WebSocket, this URL); "
                 + ("viewers only (read_only)" if self.tuning.read_only else
                    f"clients may tune {', '.join(self.tuning.targets)}")
                 + f"; {self.priority}")
        warning = exposure_warning(address, self.tuning.read_only, tls is not None)
        if warning:
            log.warn(warning)
        return server

    def _changed(self, params) -> None:
        for p in params:
            name = p.name.removeprefix("decimation.")
            if name in channels.DECIMATED:
                self.decimators[channels.DECIMATED[name]].every = int(p.value)

    def _on_event(self, event) -> None:
        values = self.tuning.changed(event)
        if values:
            self.server.publish_parameter_values(values)

    # -- channels and readers -------------------------------------------------------

    def _offer(self, topic: str, msgtype: str) -> None:
        try:
            schema = channels.schema_text(self.typestore, msgtype)
        except Exception:  # a type the bag store does not know: not offered
            self.get_logger().warn(f"not offering {topic}: no definition of {msgtype}")
            self.channels[topic] = None
            return
        self.types[topic] = msgtype
        self.channels[topic] = foxglove.Channel(
            topic, message_encoding=channels.MESSAGE_ENCODING, context=self.foxglove_context,
            schema=foxglove.Schema(name=msgtype, encoding=channels.SCHEMA_ENCODING,
                                   data=schema.encode()))

    def bypassed(self) -> bool:
        """Cut connections that reached the SDK's server around the gate; whether there were any."""
        cut = self.gate.cut_bypassers()
        if cut:
            self.get_logger().warn(f"cut {len(cut)} connection(s) that bypassed the gate "
                                   f"to the SDK's port {self.server.port} ({', '.join(cut)})")
        return bool(cut)

    def _discover(self) -> None:
        self.bypassed()
        for topic, types in self.get_topic_names_and_types():
            if topic not in self.channels and channels.offered(topic) and len(types) == 1:
                self._offer(topic, types[0])

    def watch(self, topic: str, delta: int) -> None:
        """A client subscribed (+1) or left (-1); the readers follow at the next take."""
        with self._lock:
            self._watchers[topic] = max(0, self._watchers.get(topic, 0) + delta)

    def _sync_readers(self) -> None:
        with self._lock:
            wanted = {t for t, n in self._watchers.items() if n > 0}
        for topic in set(self.readers) - wanted:
            self._readers.destroy_subscription(self.readers.pop(topic))
        for topic in wanted - set(self.readers):
            qos = interfaces.SCOPE_QOS
            if topic in channels.LATCHED:
                qos = QoSProfile(depth=interfaces.STATUS_QOS.depth,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            cls = channels.message_class(self.types[topic])
            self.readers[topic] = self._readers.create_subscription(
                cls, topic, _never_called, qos, raw=True)
            self.counts.setdefault(topic, 0)

    def _take_all(self) -> int:
        """Take what every reader holds and log it: a take and a copy, no callback, no decode."""
        self.tuning.pump()
        self._sync_readers()
        n = 0
        stamp = self.get_clock().now().nanoseconds
        for topic, sub in self.readers.items():
            log = self.channels[topic].log
            decimator = self.decimators.get(topic)
            taken = 0
            with taking(sub) as take:
                while (got := take()) is not None:
                    taken += 1
                    if decimator is None or decimator.passes():
                        log(got[0], log_time=stamp)
            self.counts[topic] += taken
            n += taken
        return n

    def close(self) -> None:
        """Stop the gate and the server (clients see it go) and the channels."""
        self.gate.stop()
        self.server.stop()
        for channel in self.channels.values():
            if channel is not None:
                channel.close()
        taken = ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items()) if n)
        self.get_logger().info(f"stopped {self.url}; forwarded from {taken or 'nothing'}")

    def destroy_node(self):
        self._readers.destroy_node()
        return super().destroy_node()


class _Listener(ServerListener):
    """The server's calls (on its own threads) into the bridge."""

    def __init__(self, bridge: FoxgloveBridge):
        self.bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self.bridge.bypassed()   # a client cut unsubscribes as it goes
        self.bridge.watch(channel.topic, +1)

    def on_unsubscribe(self, client, channel) -> None:
        self.bridge.watch(channel.topic, -1)

    def on_get_parameters(self, client, param_names, request_id=None):
        if self.bridge.bypassed():
            return []
        return self.bridge.tuning.get(list(param_names))

    def on_set_parameters(self, client, parameters, request_id=None):
        if self.bridge.bypassed():
            return []
        return self.bridge.tuning.set(list(parameters))


def _never_called(_msg) -> None:
    raise AssertionError("the readers' node is never spun")


def main(args=None) -> None:
    main_for(FoxgloveBridge, args)


if __name__ == "__main__":
    main()
