"""The executables of heli_plant (lib/heli_plant/<name>, as `ros2 run heli_plant <name>`
starts them)."""

from heli_common.entry import run


def sim() -> None:
    run("heli_plant.simulator:main")
