"""One way for every heli node to run: executor choice, spinning, clean shutdown.

EventsExecutor costs a fraction of the SingleThreadedExecutor's CPU per callback
(docs/performance.md), which holds 500 Hz across processes. Its `spin()` can hang at 100%
CPU, deaf to SIGINT, so nodes spin with `spin_once(timeout)` under our own handlers of the
stop signals (SIGINT, SIGTERM, SIGHUP, SIGQUIT: a closed terminal or Ctrl-\\ is a stop, not
a death with the board open). The handlers only set a flag, so every node's `finally` runs
(bags closed, motors at 0 V), with exit status 0 and no traceback.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from functools import partial

import rclpy
from rclpy.context import Context
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from heli_common.entry import STOP_SIGNALS

RCLError = _rclpy.RCLError

EXECUTORS = ("events", "single_threaded")
#: Discovery ranges that keep a node to this machine (ROS_AUTOMATIC_DISCOVERY_RANGE);
#: heli_common.entry sets LOCALHOST unless the user chose one.
LOCAL_RANGES = ("LOCALHOST", "OFF")
#: How often the spin loop looks at the stop flag, s.
SPIN_TIMEOUT = 0.05


class NodeExit(Exception):
    """End the process with a status and a message (lockstep stalled: 1; unobservable: 2)."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


class StopFlag:
    """Set by a stop signal or by a node that is done; read by the spin loop."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signal: int | None = None
        self.exit: NodeExit | None = None

    def set(self, signum: int | None = None) -> None:
        self.signal = signum
        self._event.set()

    def fail(self, status: int, message: str) -> None:
        """End the process with this status once the loop sees it."""
        self.exit = NodeExit(status, message)
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def clear(self) -> None:
        """Wait for the next stop (a staged shutdown's second stage)."""
        self.signal = None
        self._event.clear()


@contextlib.contextmanager
def _stderr_with_a_descriptor():
    """Return sys.stderr, or the process's own while it has none (EventsExecutor's faulthandler)."""
    try:
        sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        saved, sys.stderr = sys.stderr, sys.__stderr__
        try:
            yield
        finally:
            sys.stderr = saved
    else:
        yield


def reader_nodes(node: Node, topic: str) -> tuple[str, ...]:
    """The names of the nodes that read topic, as node's graph sees them, sorted."""
    return tuple(sorted({i.node_name for i in node.get_subscriptions_info_by_topic(topic)}))


def make_executor(kind: str, context: Context):
    """Make an executor by name: 'events' (EventsExecutor) or 'single_threaded'."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        with _stderr_with_a_descriptor():
            return EventsExecutor(context=context)
    if kind == "single_threaded":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor={kind!r} must be one of {list(EXECUTORS)}")


def executor_from_args(args: Sequence[str]) -> str:
    """Return the executor of `-p executor:=NAME`, else $HELI_EXECUTOR, else 'events'.

    Read from the arguments because the executor is made before the node exists."""
    value = os.environ.get("HELI_EXECUTOR", "events")
    for arg in args:
        if arg.startswith("executor:="):
            value = arg.split(":=", 1)[1]
    if value not in EXECUTORS:
        raise SystemExit(f"executor:={value} must be one of {list(EXECUTORS)}")
    return value


def spin_until_stopped(executor, stop: StopFlag, context: Context,
                       timeout: float = SPIN_TIMEOUT) -> None:
    """spin_once until the flag is set or the context is shut down."""
    while not stop.is_set() and context.ok():
        executor.spin_once(timeout_sec=timeout)


def install_stop_handlers(stop: StopFlag) -> None:
    """Each of STOP_SIGNALS sets the flag (and only that: the loop does the rest)."""
    def handler(signum, _frame):
        stop.set(signum)
    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)


def run_nodes(factories: Iterable[Callable[[Context, StopFlag], Node]],
              args: Sequence[str] | None = None, staged: bool = False) -> int:
    """Spin the nodes on one executor in this process until a stop signal; return the status.

    staged: a first SIGINT closes only the node made last (the plant: no more samples,
    motors at 0 V) and the others spin on until the next stop signal, so that a recorder
    among them takes what the rest of the graph still sends; any other stop signal (a
    supervisor gone: SIGTERM) closes them all."""
    args = list(sys.argv if args is None else args)
    stop = StopFlag()
    install_stop_handlers(stop)
    bad = _unreadable_params_file(args)
    if bad:
        print(f"{_name([])}: {bad}", file=sys.stderr, flush=True)
        return 2
    kind = executor_from_args(args)
    try:
        ros = PrivateContext(args, executor=kind)
    except RCLError as err:  # e.g. a params file that is not valid YAML: one line, no trace
        print(f"{_name([])}: bad ROS arguments: {' '.join(str(err).split())}",
              file=sys.stderr, flush=True)
        return 2
    nodes: list[Node] = []
    status = 0
    try:
        for factory in factories:
            try:
                node = factory(ros.context, stop)
            except (InvalidParameterTypeException, InvalidParameterValueException,
                    ParameterUninitializedException) as err:
                # A parameter given (params file, -p) with the wrong type, out of its
                # declared range or with no value (YAML null): refused at start, as any
                # other bad configuration.
                raise NodeExit(2, f"refused parameter: {' '.join(str(err).split())}") from None
            nodes.append(ros.add(node))
            say_where(node, ros.context)
        spin_until_stopped(ros.executor, stop, ros.context)
        if (staged and len(nodes) > 1 and stop.signal == signal.SIGINT
                and stop.exit is None and ros.context.ok()):
            stop.clear()  # before the plant leaves the graph, which is what the next waits for
            _close(nodes.pop(), ros)
            print(f"{_name(nodes)}: the plant is closed; the others stop at the next "
                  "signal", file=sys.stderr, flush=True)
            spin_until_stopped(ros.executor, stop, ros.context)
        if stop.exit is not None:
            raise stop.exit
    except NodeExit as err:
        print(f"{_name(nodes)}: {err.message}", file=sys.stderr, flush=True)
        status = err.status
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in reversed(nodes):
            if not _close(node, ros):
                status = status or 1
        ros.close()
    return status


def _close(node: Node, ros: PrivateContext) -> bool:
    """Call the node's close() if it has one, then destroy it; False if close() failed."""
    ok = True
    close = getattr(node, "close", None)
    if close is not None:
        try:
            close()
        except Exception as err:  # a close that fails must not skip the others
            print(f"{node.get_name()}: error while closing: {err}", file=sys.stderr)
            ok = False
    ros.destroy(node)
    return ok


class PrivateContext:
    """An rclpy Context of one's own, without rclpy's signal handlers, and one executor for it.

    close() (or leaving the `with` block) destroys every node made here or spun on the
    executor, then shuts the executor and the context down. For a process that holds other
    contexts (tests, benchmarks, a graph probe) or handles its stop signals itself
    (run_nodes)."""

    def __init__(self, args: Sequence[str] | None = None, executor: str = "events"):
        self.context = Context()
        rclpy.init(args=args, context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.executor = make_executor(executor, self.context)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise
        self._nodes: list[Node] = []

    def node(self, name: str, *, spin: bool = True, **options) -> Node:
        """Make a plain rclpy node in this context, on the executor unless spin=False."""
        return self.add(rclpy.create_node(name, context=self.context, **options), spin=spin)

    def add(self, node: Node, spin: bool = True) -> Node:
        """Own node (made in this context) until close(); on the executor unless spin=False."""
        self._nodes.append(node)
        if spin:
            self.executor.add_node(node)
        return node

    def destroy(self, node: Node) -> None:
        """Take node off the executor and destroy it now; its timers are cancelled
        first, since EventsExecutor may still run one it had queued."""
        for timer in node.timers:
            timer.cancel()
        if node in self._nodes:
            self._nodes.remove(node)
        if node in self.executor.get_nodes():
            self.executor.remove_node(node)
        node.destroy_node()

    def close(self) -> None:
        spun = [n for n in self.executor.get_nodes() if n not in self._nodes]
        for node in reversed(self._nodes + spun):
            self.destroy(node)
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> PrivateContext:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


def discovery(context: Context, environ=os.environ) -> tuple[int, str]:
    """Return (ROS domain, discovery range); an unset range is SYSTEM_DEFAULT (the subnet)."""
    return (context.get_domain_id(),
            environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "") or "SYSTEM_DEFAULT")


def say_where(node: Node, context: Context, environ=os.environ) -> None:
    """Log the node's ROS domain and discovery range.

    A class that sets WARN_WIDE_DISCOVERY (the bridge: its topics drive the rig) warns when
    the range reaches beyond this machine."""
    domain, reach = discovery(context, environ)
    peers = environ.get("ROS_STATIC_PEERS", "")
    where = (f"ROS domain {domain}, discovery {reach}"
             + (f", static peers {peers}" if peers else ""))
    log = node.get_logger()
    if getattr(node, "WARN_WIDE_DISCOVERY", False) and (reach not in LOCAL_RANGES or peers):
        log.warn(f"{where}: beyond this machine! Any host that reaches it on ROS domain "
                 f"{domain} can publish /heli/voltages and set its live parameters. Fly "
                 "the rig with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (heli's default)")
    else:
        log.info(where)


def _unreadable_params_file(args: Sequence[str]) -> str | None:
    """Say what is wrong with the first unreadable `--params-file` in args, or None.

    Names the file and the line; rcl would only say "Error parsing a event ... parse.c:782"."""
    import yaml

    for flag, path in zip(args, args[1:]):
        if flag != "--params-file":
            continue
        try:
            with open(path) as f:
                yaml.safe_load(f)
        except OSError as err:
            return f"--params-file {path}: cannot read ({err.strerror})"
        except yaml.YAMLError as err:
            return f"--params-file {path}: not valid YAML ({' '.join(str(err).split())})"
    return None


def _name(nodes: list[Node]) -> str:
    # A node refused in its constructor does not exist yet: name the executable.
    return nodes[-1].get_name() if nodes else os.path.basename(sys.argv[0] or "heli")


def main_for(node_class, args: Sequence[str] | None = None) -> None:
    """Run one node class in its own process: the body of every node's `main()`.

    The class is called as node_class(context=..., stop=...); a NodeExit raised in its
    constructor (a refused configuration) ends the process with its status."""
    sys.exit(run_nodes([lambda context, stop: node_class(context=context, stop=stop)], args))


class TakenReaders:
    """Subscriptions that wake no executor; the owner takes what they hold in batches.

    They live on a hidden node that nothing spins (`_<owner>_taken`; name: for a graph that
    looks for it, not renamed by -r). A message then costs a take, not an executor wake-up:
    for what a node looks at, not what it answers."""

    def __init__(self, owner: Node, context: Context | None = None, name: str | None = None):
        self.node = Node(name or f"_{owner.get_name()}_taken", context=context,
                         start_parameter_services=False, use_global_arguments=False,
                         enable_rosout=False)

    def subscribe(self, msg_type, topic: str, qos, raw: bool = False):
        return self.node.create_subscription(msg_type, topic, _never_spun, qos, raw=raw)

    @staticmethod
    def take_all(subscription) -> list[tuple[object, dict]]:
        """Every (message, message info) the subscription holds (take_all)."""
        return take_all(subscription)

    def destroy(self) -> None:
        self.node.destroy_node()


def _never_spun(_msg) -> None:
    raise AssertionError("a TakenReaders node is never spun")


class taking:
    """`with taking(subscription) as take:` each take() is the next (message, info), or None.

    Oldest first. info holds rmw's source_timestamp and received_timestamp in ns; a raw
    subscription's message is its CDR bytes. rclpy has no public take: its executors and
    wait_for_message call the handle's take_message, as this does. The handle is held for
    the block, so the subscription cannot be destroyed mid-batch. A class rather than a
    generator: a take costs the rmw call and nothing more."""

    __slots__ = ("_handle", "_take")

    def __init__(self, subscription):
        self._handle = subscription.handle
        self._take = partial(self._handle.take_message, subscription.msg_type,
                             subscription.raw)

    def __enter__(self) -> Callable[[], tuple[object, dict] | None]:
        self._handle.__enter__()
        return self._take

    def __exit__(self, *exc) -> None:
        self._handle.__exit__(*exc)


def take_all(subscription) -> list[tuple[object, dict]]:
    """Every (message, message info) the subscription holds, oldest first (taking)."""
    with taking(subscription) as take:
        return list(iter(take, None))
