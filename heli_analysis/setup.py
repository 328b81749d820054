"""Build of the heli_analysis ament_python package; executables go to lib/heli_analysis
(setup.cfg)."""

from setuptools import find_packages, setup

package_name = "heli_analysis"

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
            "design = heli_analysis.verbs:design",
            "estimate-noise = heli_analysis.verbs:estimate_noise",
            "export = heli_analysis.verbs:export",
            "identify = heli_analysis.verbs:identify",
        ],
    },
)
