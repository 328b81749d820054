"""Build of the heli_offline ament_python package; executables go to lib/heli_offline
(setup.cfg)."""

from setuptools import find_packages, setup

package_name = "heli_offline"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="heli developers",
    maintainer_email="heli@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [],
        "heli.verbs": [
            "sim = heli_offline.verbs:sim",
            "sweep = heli_offline.verbs:sweep",
            "analyze = heli_offline.verbs:analyze",
            "report = heli_offline.verbs:report",
        ],
    },
)
