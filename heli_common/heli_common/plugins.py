"""Load and check a user's class named `package.module:Class` before a node runs it.

Errors raise PluginError saying what is wrong (the caller names the parameter). Plain
Python, no ROS.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping, Sequence


class PluginError(ValueError):
    """A class name that cannot be used: the message says which and why."""


def load_class(spec: str) -> type:
    """The class `Class` of module `package.module`, named `package.module:Class`."""
    module_name, sep, class_name = str(spec).partition(":")
    if not sep or not module_name or not class_name.isidentifier() \
            or not all(part.isidentifier() for part in module_name.split(".")):
        raise PluginError("must name a class as package.module:Class, e.g. "
                          "heli_my_controller.pole_placement:PolePlacement")
    try:
        module = importlib.import_module(module_name)
    except Exception as err:
        hint = (" (is its package built and on PYTHONPATH, e.g. its install/setup.bash "
                "sourced?)" if isinstance(err, ModuleNotFoundError) else "")
        raise PluginError(f"module {module_name} is not importable: "
                          f"{type(err).__name__}: {err}{hint}") from None
    cls = getattr(module, class_name, None)
    if cls is None:
        found = sorted(n for n, v in vars(module).items()
                       if inspect.isclass(v) and v.__module__ == module.__name__)
        raise PluginError(f"module {module_name} has no {class_name} "
                          f"(its classes: {found})")
    if not inspect.isclass(cls):
        raise PluginError(f"{class_name} is a {type(cls).__name__}, not a class")
    return cls


def require_methods(obj: object, methods: Mapping[str, Sequence[str]]) -> None:
    """obj has each method, callable with the arguments named (positionally)."""
    for name, args in methods.items():
        method = getattr(obj, name, None)
        want = f"{name}({', '.join(args)})"
        if not callable(method):
            raise PluginError(f"{type(obj).__name__} has no method {want}: it "
                              f"must have {', '.join(methods)}")
        try:
            inspect.signature(method).bind(*args)
        except TypeError:
            raise PluginError(f"{type(obj).__name__}.{name}{inspect.signature(method)} "
                              f"cannot be called as {want}") from None
        except ValueError:  # no signature to inspect (a builtin): take it on trust
            pass
