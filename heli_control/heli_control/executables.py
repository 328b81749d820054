"""The executables of heli_control, as `ros2 run heli_control <name>` starts them."""

from heli_common.entry import run


def controller() -> None:
    run("heli_control.controller_node:main")


def open_loop() -> None:
    run("heli_control.open_loop:main")
