"""The executables of heli_foxglove, as `ros2 run heli_foxglove <name>` starts them."""

from heli_common.entry import run


def bridge() -> None:
    run("heli_foxglove.bridge:main")
