"""Tuning from Foxglove: the controller's and estimator's parameters, via the nodes' services.

Offered through the protocol's parameters capability, read and forwarded with rclpy's
AsyncParameterClient, so the Parameters panel retunes the running nodes and their own checks
decide. Parameter p of node /n is '/n.p' to a client (as ROS's foxglove_bridge names them).
Values go out with the SDK's type hints (a double as float64, so 90.0 stays a double); a
value a client sends is typed to what the node declared, and one that does not fit is
refused here, naming value and type. A refusal, the node's or ours, reaches the clients as
an error status with the reason; values sent back are read from the node afterwards, so a
refused value never shows as set.

Threads: the SDK calls get() and set() on its own thread and waits there; each request is a
coroutine that pump() advances on the thread that spins the node, so rclpy is only used from
that thread.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterable

import foxglove
from foxglove import ParameterType

from heli_common.parameter_values import (
    BOOL_ARRAY,
    BYTE_ARRAY,
    DOUBLE,
    DOUBLE_ARRAY,
    INTEGER_ARRAY,
    NOT_SET,
    STRING_ARRAY,
    ParamError,
    from_parameter_value,
    inferred_type,
    shown,
    to_parameter,
    typed,
)

#: Wall-clock seconds a request waits for the nodes before the client is told so.
ANSWER_TIMEOUT = 3.0
#: While the bridge is this young (s), a request waits up to DISCOVERY_WAIT s for a node's
#: parameter services to be discovered; later, a node whose services are not there is
#: not running, and waiting would only hold the client's connection up.
STARTUP = 10.0
DISCOVERY_WAIT = 2.0


class RefusedValue(ParamError):
    """A name the bridge refuses before any node sees it; says why."""


def full_name(node: str, param: str) -> str:
    return f"{node}.{param}"


def split_name(name: str) -> tuple[str, str]:
    """('/node', 'param') of '/node.param' (a parameter's own name may hold dots)."""
    node, sep, param = name.partition(".")
    if not sep or not node.startswith("/") or not param:
        raise RefusedValue(f"parameter name {name!r} must be /node.parameter, "
                           "e.g. /controller.Q")
    return node, param


def to_foxglove(name: str, ros_type: int, value) -> foxglove.Parameter:
    """A ROS parameter value (as rclpy gives it) as a Foxglove Parameter."""
    if ros_type == DOUBLE:
        return foxglove.Parameter(name, value=float(value), type=ParameterType.Float64)
    if ros_type == DOUBLE_ARRAY:
        return foxglove.Parameter(name, value=[float(v) for v in value],
                                  type=ParameterType.Float64Array)
    if ros_type == BYTE_ARRAY:
        return foxglove.Parameter(name, value=b"".join(value), type=ParameterType.ByteArray)
    if ros_type in (BOOL_ARRAY, INTEGER_ARRAY, STRING_ARRAY):
        return foxglove.Parameter(name, value=list(value))
    return foxglove.Parameter(name, value=value)


class _NextPump:
    """Awaited: the coroutine goes on at the next pump()."""

    def __await__(self):
        yield


class _Job:
    def __init__(self, coro, deadline: float):
        self.coro = coro
        self.deadline = deadline
        self.result: list = []
        self.done = threading.Event()

    def finish(self, result: list) -> None:
        self.result = result
        self.done.set()


class Tuning:
    """The `targets` nodes' parameters for one server's clients, with an error status to report."""

    def __init__(self, node, targets: Iterable[str], *, read_only: bool = False,
                 timeout: float = ANSWER_TIMEOUT):
        from rclpy.parameter_client import AsyncParameterClient

        self.targets = [t if t.startswith("/") else "/" + t for t in targets]
        self.clients = {t: AsyncParameterClient(node, t) for t in self.targets}
        self.read_only = read_only
        self.timeout = timeout
        self.report: Callable[[str, str], None] = lambda key, message: None
        self.clear: Callable[[str], None] = lambda key: None
        self._new: queue.SimpleQueue = queue.SimpleQueue()
        self._running: list[_Job] = []
        self._born = time.monotonic()

    # -- the SDK's thread -------------------------------------------------------------

    def get(self, names: list[str]) -> list[foxglove.Parameter]:
        """Return the values of `names` ('/node.param'; none: every parameter of each answering
        node)."""
        return self._call(self._get(names))

    def set(self, parameters: list[foxglove.Parameter]) -> list[foxglove.Parameter]:
        """Set each parameter on its node; the values in force afterwards."""
        return self._call(self._set([(p.name, p.get_value()) for p in parameters]))

    def _call(self, coro) -> list:
        job = _Job(coro, time.monotonic() + self.timeout)
        self._new.put(job)
        job.done.wait(self.timeout + 1.0)
        return job.result

    # -- the node's thread ------------------------------------------------------------

    def pump(self) -> None:
        """Advance every request by what its nodes have answered."""
        while True:
            try:
                self._running.append(self._new.get_nowait())
            except queue.Empty:
                break
        now = time.monotonic()
        running = []
        for job in self._running:
            try:
                job.coro.send(None)
            except StopIteration as done:
                job.finish(done.value)
                continue
            except Exception as err:  # a node's odd answer must not stop the bridge
                self.report("tuning", f"parameter request failed: {type(err).__name__}: {err}")
                job.finish([])
                continue
            if now > job.deadline:
                job.coro.close()
                self.report("tuning", f"no answer from {', '.join(self.targets)} within "
                            f"{self.timeout:g} s")
                job.finish([])
            else:
                running.append(job)
        self._running = running

    def changed(self, event) -> list[foxglove.Parameter]:
        """The values a rcl_interfaces/ParameterEvent of a target node brings."""
        if event.node not in self.clients:
            return []
        return [to_foxglove(full_name(event.node, p.name), p.value.type,
                            from_parameter_value(p.value))
                for p in list(event.new_parameters) + list(event.changed_parameters)
                if p.value.type != NOT_SET]

    async def _ready(self, target: str) -> bool:
        """Whether target's parameter services answer (waited for at start-up)."""
        client = self.clients[target]
        deadline = time.monotonic() + DISCOVERY_WAIT
        while not client.services_are_ready():
            if time.monotonic() > deadline or time.monotonic() - self._born > STARTUP:
                return False
            await _NextPump()
        return True

    async def _declared(self, target: str) -> list[str]:
        return list((await self.clients[target].list_parameters()).result.names)

    async def _values(self, target: str, names: list[str] | None = None) -> list:
        """Return target's values in force of `names` it declares (None: all); none if it is
        silent."""
        client = self.clients[target]
        if not await self._ready(target):
            return []
        declared = await self._declared(target)
        # A get that names one undeclared parameter answers none: ask for known ones.
        names = declared if names is None else [n for n in names if n in declared]
        if not names:
            return []
        got = await client.get_parameters(names)
        return [to_foxglove(full_name(target, n), v.type, from_parameter_value(v))
                for n, v in zip(names, got.values) if v.type != NOT_SET]

    async def _get(self, names: list[str]) -> list:
        wanted: dict[str, list[str] | None] = {t: None for t in self.targets}
        if names:
            wanted = {}
            for name in names:
                try:
                    target, param = split_name(name)
                except RefusedValue:
                    continue
                if target in self.clients:
                    wanted.setdefault(target, []).append(param)
        out = []
        for target, params in wanted.items():
            out += await self._values(target, params)
        return out

    async def _set(self, requested: list[tuple[str, object]]) -> list:
        by_target: dict[str, dict[str, object]] = {}
        for name, value in requested:
            try:
                target, param = split_name(name)
            except RefusedValue as err:
                self.report(name, str(err))
                continue
            if target not in self.clients:
                self.report(name, f"{name} not set: this bridge tunes "
                            f"{', '.join(self.targets)} only")
                continue
            if self.read_only:
                self.report(name, f"{name} not set: this bridge is read-only "
                            "(read_only:=true); it shows parameters and changes none")
            by_target.setdefault(target, {})[param] = value
        out = []
        for target, values in by_target.items():
            client = self.clients[target]
            if not await self._ready(target):
                for param in values:
                    self.report(full_name(target, param),
                                f"{target} does not answer (is it running?); {param} not set")
                continue
            names = list(values)
            if not self.read_only:
                declared = set(await self._declared(target))
                known = [p for p in names if p in declared]
                types = {}
                if known:
                    got = await client.get_parameters(known)
                    types = {p: v.type for p, v in zip(known, got.values)}
                sent, msgs = [], []
                for param in names:
                    full = full_name(target, param)
                    try:  # an undeclared one is sent too: the node says why it refuses
                        kind = types.get(param) or inferred_type(full, values[param])
                        value = typed(full, values[param], kind)
                    except ParamError as err:
                        self.report(full, str(err))
                        continue
                    sent.append(param)
                    msgs.append(to_parameter(param, value, kind))
                if msgs:
                    answer = await client.set_parameters(msgs)
                    for param, result in zip(sent, answer.results):
                        full = full_name(target, param)
                        if result.successful:
                            self.clear(full)
                        else:
                            self.report(full, f"{target} refused {param} = "
                                        f"{shown(values[param])}: {result.reason}")
            out += await self._values(target, names)
        return out
