"""The executables of heli_estimator, as `ros2 run heli_estimator <name>` starts them."""

from heli_common.entry import run


def estimator() -> None:
    run("heli_estimator.estimator_node:main")
