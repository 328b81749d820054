"""The executables of heli_joystick, as `ros2 run heli_joystick <name>` starts them."""

from heli_common.entry import run


def joy() -> None:
    run("heli_joystick.joy:main")


def teleop() -> None:
    run("heli_joystick.teleop:main")


def keyboard() -> None:
    run("heli_joystick.keyboard:main")


def reference() -> None:
    run("heli_joystick.reference:main")
