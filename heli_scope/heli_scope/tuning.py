"""The tuning panel's model, without Qt: a node's parameters, and the gains in force.

Parameters are read and written through the standard rcl_interfaces services (rclpy's
AsyncParameterClient, so any ROS 2 node works) and kept as rows; the gains and poles come as
text from the status messages. RemoteParameters lives on the thread that spins its node:
poll() there sends what was asked and takes in the answers (futures polled, no callbacks);
rows() and version may be read from any thread. Values are typed as `heli param` types them
(heli_common.parameter_values).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from heli_common.parameter_values import (
    TYPE_NAMES,
    ParamError,
    from_parameter_value,
    parse_value,
    to_parameter_value,
)

#: Wall-clock seconds a request may wait for its answer before the panel says so.
ANSWER_TIMEOUT = 5.0

_STRING, _STRING_ARRAY = 4, 9  # rcl_interfaces/ParameterType


@dataclass(frozen=True)
class ParamRow:
    """One parameter as the panel shows it: `state` '', 'pending', 'accepted' or 'refused'."""

    name: str
    type: int
    value: Any
    description: str = ""
    read_only: bool = False
    range: str = ""
    constraints: str = ""
    state: str = ""
    reason: str = ""

    @property
    def type_name(self) -> str:
        return TYPE_NAMES.get(self.type, str(self.type))

    @property
    def text(self) -> str:
        return format_value(self.value)

    @property
    def tooltip(self) -> str:
        parts = [f"{self.name} ({self.type_name}{', read only' if self.read_only else ''})",
                 self.description]
        if self.range:
            parts.append(f"range {self.range}")
        if self.constraints:
            parts.append(f"one of: {self.constraints}")
        return "\n".join(p for p in parts if p)


def format_value(value: Any) -> str:
    """Return a parameter value as the panel's text field shows it (YAML, read by parse_value)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if value is None:
        return ""
    return str(value)


def value_from_text(text: str, declared_type: int | None):
    """Return the value typed for a declared_type; a string parameter keeps the text ('true')."""
    if declared_type == _STRING:
        return text
    value = parse_value(text.strip())
    if declared_type == _STRING_ARRAY and isinstance(value, list):
        return [str(v) for v in value]
    return value


def _range_text(descriptor) -> str:
    for r in list(descriptor.floating_point_range) + list(descriptor.integer_range):
        return f"[{r.from_value:g}, {r.to_value:g}]"
    return ""


class RemoteParameters:
    """One node's parameters, read and set through its services from the caller's spun `node`."""

    def __init__(self, node, target: str, timeout: float = ANSWER_TIMEOUT):
        from rclpy.parameter_client import AsyncParameterClient

        self.target = target if target.startswith("/") else "/" + target
        self.node = node
        self.timeout = timeout
        self.client = AsyncParameterClient(node, self.target)
        self._events = self.client.on_parameter_event(self._on_event)
        self._lock = threading.Lock()
        self._rows: dict[str, ParamRow] = {}
        self._order: list[str] = []
        self.version = 0            # bumped on every change a panel should show
        self.state = f"waiting for {self.target}"
        self.connected = False
        self.loaded = False         # a full read (list, describe, get) has come back
        self._pending: list[tuple[str, Any, float, Any]] = []  # (kind, future, deadline, data)
        self._wanted: list[tuple[str, str]] = []                # (name, text) to set
        self._requested_lock = threading.Lock()
        self._refresh_wanted = True

    # -- any thread ------------------------------------------------------------------

    def rows(self) -> list[ParamRow]:
        with self._lock:
            return [self._rows[n] for n in self._order if n in self._rows]

    def row(self, name: str) -> ParamRow | None:
        with self._lock:
            return self._rows.get(name)

    def request_set(self, name: str, text: str) -> None:
        """Ask for name := text (parsed as `heli param set` does); sent on the next poll."""
        with self._lock:  # the verdict on an earlier request is no longer current
            if name in self._rows:
                self._rows[name] = replace(self._rows[name], state="pending", reason="")
                self.version += 1
        with self._requested_lock:
            self._wanted.append((name, text))

    def request_refresh(self) -> None:
        self._refresh_wanted = True

    # -- the spinning thread -----------------------------------------------------------

    def poll(self, now: float | None = None) -> None:
        """Send what was asked, take in the answers, time out the silent ones."""
        now = time.monotonic() if now is None else now
        ready = self.client.services_are_ready()
        if ready != self.connected:
            self.connected = ready
            if ready:
                self._refresh_wanted = True
            else:
                self._set_state(f"{self.target} is not answering (waiting for it)")
        if ready and self._refresh_wanted and not any(k == "list" for k, *_ in self._pending):
            self._refresh_wanted = False
            self._set_state(f"reading the parameters of {self.target}")
            self._send("list", self.client.list_parameters(), now)
        with self._requested_lock:
            wanted, self._wanted = self._wanted, []
        for name, text in wanted:
            self._send_set(name, text, now)
        pending, self._pending = self._pending, []   # answers may send more
        still = []
        for kind, future, deadline, data in pending:
            if future.done():
                try:
                    self._answer(kind, future.result(), data, now)
                except Exception as err:  # an answer we cannot read: say so, keep going
                    self._set_state(f"{self.target}: bad answer to {kind}: {err}")
            elif now > deadline:
                future.cancel()
                self._timed_out(kind, data)
            else:
                still.append((kind, future, deadline, data))
        self._pending = still + self._pending

    def _send(self, kind: str, future, now: float, data=None) -> None:
        self._pending.append((kind, future, now + self.timeout, data))

    def _send_set(self, name: str, text: str, now: float) -> None:
        from rcl_interfaces.msg import Parameter

        row = self.row(name)
        if row is None:
            self._update(name, None, state="refused",
                         reason=f"{self.target} has no parameter {name!r}")
            return
        try:
            value = value_from_text(text, row.type)
            msg = Parameter(name=name, value=to_parameter_value(value, row.type))
        except ParamError as err:
            self._update(name, None, state="refused", reason=str(err))
            return
        if not self.connected:
            self._update(name, None, state="refused",
                         reason=f"{self.target} is not answering; nothing was sent")
            return
        self._update(name, None, state="pending", reason="")
        self._send("set", self.client.set_parameters([msg]), now,
                   (name, from_parameter_value(msg.value)))

    def _answer(self, kind: str, response, data, now: float) -> None:
        if kind == "list":
            names = sorted(response.result.names)
            with self._lock:
                self._order = names
            self._send("describe", self.client.describe_parameters(names), now, names)
            self._send("get", self.client.get_parameters(names), now, names)
        elif kind == "describe":
            with self._lock:
                for name, d in zip(data, response.descriptors):
                    old = self._rows.get(name) or ParamRow(name, d.type, None)
                    self._rows[name] = replace(
                        old, type=d.type or old.type, description=d.description,
                        read_only=d.read_only, range=_range_text(d),
                        constraints=d.additional_constraints)
                self.version += 1
        elif kind == "get":
            with self._lock:
                for name, pv in zip(data, response.values):
                    old = self._rows.get(name) or ParamRow(name, pv.type, None)
                    self._rows[name] = replace(old, value=from_parameter_value(pv))
                self.version += 1
            if len(data) == len(self._order):
                self.loaded = True
                self._set_state(f"{self.target}: {len(data)} parameters")
        elif kind == "set":
            name, value = data
            result = response.results[0]
            if result.successful:
                self._update(name, value, state="accepted", reason="")
                self._send("get", self.client.get_parameters([name]), now, [name])
            else:
                self._update(name, None, state="refused",
                             reason=result.reason or "(refused; the node gave no reason)")

    def _timed_out(self, kind: str, data) -> None:
        if kind == "set":
            self._update(data[0], None, state="refused",
                         reason=f"{self.target} did not answer within {self.timeout:g} s")
        else:
            self._refresh_wanted = True
            self._set_state(f"{self.target} did not answer {kind} within {self.timeout:g} s")

    def _on_event(self, event) -> None:
        """A change made by anyone (this panel, `heli param`, the node itself)."""
        if event.node != self.target:
            return
        with self._lock:
            for p in list(event.new_parameters) + list(event.changed_parameters):
                old = self._rows.get(p.name) or ParamRow(p.name, p.value.type, None)
                self._rows[p.name] = replace(old, value=from_parameter_value(p.value))
                if p.name not in self._order:
                    self._order = sorted(self._order + [p.name])
            for p in event.deleted_parameters:
                self._rows.pop(p.name, None)
            self.version += 1

    def _update(self, name: str, value, **changes) -> None:
        with self._lock:
            old = self._rows.get(name) or ParamRow(name, 0, None)
            if value is not None:
                changes["value"] = value
            self._rows[name] = replace(old, **changes)
            self.version += 1

    def _set_state(self, text: str) -> None:
        with self._lock:
            self.state = text
            self.version += 1


# -- status topics as text -----------------------------------------------------------

def _matrix_text(name: str, m) -> str:
    if not m.rows or not m.cols:
        return ""
    a = np.asarray(m.data, dtype=float).reshape(m.rows, m.cols)
    rows = ["[" + " ".join(f"{v:9.3f}" for v in row) + "]" for row in a]
    pad = " " * (len(name) + 3)
    return f"{name} = " + ("\n" + pad).join(rows)


def poles_text(real, imag) -> str:
    """Poles as 'a ± bj', conjugate pairs once, sorted by real part."""
    poles = sorted((complex(r, i) for r, i in zip(real, imag)), key=lambda p: (p.real, p.imag))
    out, used = [], [False] * len(poles)
    for i, p in enumerate(poles):
        if used[i]:
            continue
        used[i] = True
        if abs(p.imag) > 1e-9:
            for j in range(i + 1, len(poles)):
                if not used[j] and abs(poles[j] - p.conjugate()) < 1e-6 * max(1.0, abs(p)):
                    used[j] = True
                    break
            out.append(f"{p.real:.3f} ± {abs(p.imag):.3f}j")
        else:
            out.append(f"{p.real:.3f}")
    return ", ".join(out)


def _scalars(msg, names) -> str:
    parts = [f"{n} = {getattr(msg, n):.4g}" for n in names
             if math.isfinite(getattr(msg, n, math.nan))]
    return ", ".join(parts)


def controller_status_text(msg) -> str:
    """The gains and closed-loop poles a heli_msgs/ControllerStatus says are in force."""
    lines = [f"mode {msg.mode} on the {msg.state_source}"
             + (f", anti-windup {msg.anti_windup}" if msg.anti_windup else "")]
    for name in ("k", "p"):
        text = _matrix_text(name.upper(), getattr(msg, name))
        if text:
            lines.append(text)
    scalars = _scalars(msg, ("k_pp", "k_pd", "k_rp", "rho", "k_ep", "k_ei", "k_ed"))
    if scalars:
        lines.append(scalars)
    if msg.poles_real:
        lines.append("poles: " + poles_text(msg.poles_real, msg.poles_imag))
    if msg.controllability_rank:
        lines.append(f"controllability rank {msg.controllability_rank}")
    return "\n".join(lines)


def estimator_status_text(msg) -> str:
    """The estimator's gain and poles a heli_msgs/EstimatorStatus says are in force."""
    lines = [f"{msg.method or 'observer'} measuring {', '.join(msg.measured) or '(nothing)'}"]
    text = _matrix_text("L", msg.l)
    if text:
        lines.append(text)
    if msg.poles_real:
        lines.append("poles: " + poles_text(msg.poles_real, msg.poles_imag))
    if msg.observability_rank:
        lines.append(f"observability rank {msg.observability_rank}"
                     + (f", unobservable: {', '.join(msg.unobservable)}"
                        if msg.unobservable else ""))
    return "\n".join(lines)
