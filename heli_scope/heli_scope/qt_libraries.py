"""Check the system libraries Qt needs for the scope's window before Qt is loaded.

A Qt platform plugin that cannot load aborts the process with "Could not load the Qt
platform plugin", naming neither the library nor its package. The wheel's plugin and the Qt
libraries it uses name their dependencies (ELF DT_NEEDED); each one not in the wheel is
dlopen'd, and those that fail are named with the Debian/Ubuntu package that provides them
(heli_scope/README.md lists them).
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import re
import struct
from collections.abc import Callable
from pathlib import Path

#: soname: the Debian/Ubuntu package that provides it (Qt 6.5+ on X11, and what its
#: GUI library needs on any platform).
DEBIAN_PACKAGES = {
    "libxcb-cursor.so.0": "libxcb-cursor0",
    "libxcb-icccm.so.4": "libxcb-icccm4",
    "libxcb-image.so.0": "libxcb-image0",
    "libxcb-keysyms.so.1": "libxcb-keysyms1",
    "libxcb-randr.so.0": "libxcb-randr0",
    "libxcb-render-util.so.0": "libxcb-render-util0",
    "libxcb-render.so.0": "libxcb-render0",
    "libxcb-shape.so.0": "libxcb-shape0",
    "libxcb-shm.so.0": "libxcb-shm0",
    "libxcb-sync.so.1": "libxcb-sync1",
    "libxcb-util.so.1": "libxcb-util1",
    "libxcb-xfixes.so.0": "libxcb-xfixes0",
    "libxcb-xkb.so.1": "libxcb-xkb1",
    "libxcb-xinput.so.0": "libxcb-xinput0",
    "libxcb.so.1": "libxcb1",
    "libX11-xcb.so.1": "libx11-xcb1",
    "libX11.so.6": "libx11-6",
    "libxkbcommon-x11.so.0": "libxkbcommon-x11-0",
    "libxkbcommon.so.0": "libxkbcommon0",
    "libGL.so.1": "libgl1",
    "libEGL.so.1": "libegl1",
    "libOpenGL.so.0": "libopengl0",
    "libfontconfig.so.1": "libfontconfig1",
    "libfreetype.so.6": "libfreetype6",
    "libdbus-1.so.3": "libdbus-1-3",
    "libglib-2.0.so.0": "libglib2.0-0",
    "libgthread-2.0.so.0": "libglib2.0-0",
    "libwayland-client.so.0": "libwayland-client0",
    "libwayland-cursor.so.0": "libwayland-cursor0",
    "libwayland-egl.so.1": "libwayland-egl1",
}
_DT_NEEDED, _DT_STRTAB, _PT_LOAD, _PT_DYNAMIC = 1, 5, 1, 2
_MISSING = re.compile(r"(\S+\.so[.\d]*): cannot open shared object file")


def needed(path: Path) -> list[str]:
    """The DT_NEEDED sonames of a 64-bit little-endian ELF file ([] for another)."""
    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        return []
    phoff, = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    loads, dynamic = [], None
    for i in range(phnum):
        kind, _flags, offset, vaddr, _paddr, filesz = struct.unpack_from(
            "<IIQQQQ", data, phoff + i * phentsize)
        if kind == _PT_LOAD:
            loads.append((vaddr, offset, filesz))
        elif kind == _PT_DYNAMIC:
            dynamic = (offset, filesz)
    if dynamic is None:
        return []
    entries = [struct.unpack_from("<qQ", data, dynamic[0] + 16 * i)
               for i in range(dynamic[1] // 16)]
    strtab = next((value for tag, value in entries if tag == _DT_STRTAB), None)
    base = next((off + strtab - va for va, off, size in loads if va <= strtab < va + size), None)
    if base is None:
        return []
    out = []
    for tag, value in entries:
        if tag == _DT_NEEDED:
            end = data.index(b"\0", base + value)
            out.append(data[base + value:end].decode())
    return out


def qt_root() -> Path | None:
    """PySide6's Qt directory (lib/, plugins/), found without importing Qt."""
    spec = importlib.util.find_spec("PySide6")
    if spec is None or not spec.submodule_search_locations:
        return None
    root = Path(list(spec.submodule_search_locations)[0]) / "Qt"
    return root if root.is_dir() else None


def platform_of(env=os.environ) -> str:
    """Return the Qt platform plugin to load: QT_QPA_PLATFORM's, else xcb with DISPLAY, wayland."""
    chosen = env.get("QT_QPA_PLATFORM", "").split(";")[0].split(":")[0].strip()
    if chosen:
        return chosen
    return "xcb" if env.get("DISPLAY") or not env.get("WAYLAND_DISPLAY") else "wayland"


def missing(platform: str, root: Path | None = None,
            load: Callable[[str], object] = ctypes.CDLL) -> list[str]:
    """Return the system libraries the platform plugin and its Qt libraries need but cannot load."""
    root = root or qt_root()
    plugin = None if root is None else root / "plugins" / "platforms" / f"libq{platform}.so"
    if plugin is None or not plugin.is_file():
        return []
    lib = root / "lib"
    out: list[str] = []
    seen: set[str] = set()
    todo = [plugin]
    while todo:
        for soname in needed(todo.pop()):
            if soname in seen:
                continue
            seen.add(soname)
            if (lib / soname).is_file():
                todo.append(lib / soname)   # the wheel's own Qt: what it needs in turn
                continue
            try:
                load(soname)
            except OSError as err:
                # a library that is there but misses one of its own names that one
                m = _MISSING.search(str(err))
                name = m.group(1) if m else soname
                if name not in out:
                    out.append(name)
    return out


def problem(env=os.environ, root: Path | None = None,
            load: Callable[[str], object] = ctypes.CDLL) -> str | None:
    """What to install before Qt can open the scope here, or None."""
    platform = platform_of(env)
    absent = missing(platform, root, load)
    if not absent:
        return None
    named = [f"{so} ({DEBIAN_PACKAGES[so]})" if so in DEBIAN_PACKAGES else
             f"{so} (find its package: apt-file search {so})" for so in absent]
    packages = sorted({DEBIAN_PACKAGES[so] for so in absent if so in DEBIAN_PACKAGES})
    install = f" Install on Debian/Ubuntu: sudo apt-get install {' '.join(packages)}." \
        if packages else ""
    return (f"heli scope: Qt's {platform} platform plugin cannot load: the system "
            f"libraries {', '.join(named)} are missing.{install} (heli_scope/README.md "
            "lists what Qt needs.) Or draw offscreen: heli scope --snapshot scope.png")
