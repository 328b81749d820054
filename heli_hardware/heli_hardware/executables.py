"""The executables of heli_hardware (lib/heli_hardware/<name>, as `ros2 run heli_hardware
<name>` starts them)."""

from heli_common.entry import run


def bridge() -> None:
    run("heli_hardware.bridge:main")
