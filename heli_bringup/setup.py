"""Build of the heli_bringup ament_python package; executables go to lib/heli_bringup
(setup.cfg)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "heli_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("bin", ["scripts/heli"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="heli developers",
    maintainer_email="heli@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "heli = heli_bringup.cli:entry",
            "composed = heli_bringup.executables:composed",
        ],
        "heli.verbs": [
            "run = heli_bringup.verbs:run",
            "up = heli_bringup.verbs:up",
            "param = heli_bringup.verbs:param",
            "demo = heli_bringup.verbs:demo",
            "rig = heli_bringup.verbs:rig",
        ],
    },
)
