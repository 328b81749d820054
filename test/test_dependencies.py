"""The packages point one way: each imports only packages below it, and each package.xml
declares exactly the packages its code imports, no more and no less. Read from the
source (ast), no ROS needed."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The layers, lowest first: a package may import only packages of lower layers.
LAYERS = (
    ("heli_msgs",),
    ("heli_common",),
    ("heli_plant",),
    ("heli_hardware", "heli_control", "heli_estimator", "heli_joystick"),
    ("heli_bag",),
    ("heli_record", "heli_analysis", "heli_scope", "heli_foxglove"),
    ("heli_offline",),
    ("heli_grade",),
    ("heli_bringup",),
    ("heli_bench",),
    ("heli_doctor",),
)
LAYER = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}

#: Top-level Python modules that are ROS packages of the same name.
ROS_MODULES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "std_msgs", "std_srvs",
               "sensor_msgs", "rosgraph_msgs", "ament_index_python"}
#: Third-party Python modules and the rosdep keys that provide them.
PYTHON_KEYS = {"numpy": "python3-numpy", "control": "python3-control",
               "scipy": "python3-scipy", "yaml": "python3-yaml",
               "rosbags": "python3-rosbags", "matplotlib": "python3-matplotlib",
               "pyqtgraph": "python3-pyqtgraph", "PySide6": "python3-pyside6",
               "pygame": "python3-pygame", "foxglove": "python3-foxglove-sdk",
               "pandas": "python3-pandas", "pyarrow": "python3-pyarrow", "tqdm": "python3-tqdm",
               "dask": "python3-dask", "threadpoolctl": "python3-threadpoolctl",
               "psutil": "python3-psutil", "ruamel": "python3-ruamel.yaml"}
#: Modules that no package.xml can name, and why.
NOT_DECLARED = {"quanser": "Quanser's HIL SDK: installed by hand on a rig PC (docs/real-rig.md), "
                "imported only when a real board is opened"}
#: Dependencies a package has without importing them, and why.
NOT_IMPORTED = {
    "heli_bag": {"heli_msgs": "reads share/heli_msgs/msg/*.msg into each bag"},
    "heli_foxglove": {"heli_msgs": "its types are imported by name when a client subscribes; "
                      "its .msg files are the channels' schemas"},
    "heli_offline": {"python3-pyarrow": "pandas writes sweep.parquet through it"},
    "heli_bringup": {p: "starts its executables (scenarios name them)" for p in
                     ("heli_plant", "heli_control", "heli_estimator", "heli_record")}
                    | {"heli_foxglove": "starts its bridge (heli up --foxglove)"},
    "heli_bench": {"heli_hardware": "starts its bridge on the emulated board"},
}
#: A string naming a module of a heli package (`importlib`, `heli_common.entry.run`).
MODULE_STRING = re.compile(r"^(heli_[a-z]+)(?:\.[A-Za-z_][A-Za-z0-9_]*)+(?::[A-Za-z_]\w*)?$")


def python_packages() -> list[str]:
    out = []
    for xml in sorted(ROOT.glob("*/package.xml")):
        build_type = ET.parse(xml).getroot().findtext("export/build_type")
        if build_type == "ament_python":
            out.append(xml.parent.name)
    return out


def imported(package: str) -> dict[str, set[str]]:
    """{top-level module: {files that import it}} over the package's Python code, with
    the heli modules named in strings (imported at run time)."""
    out: dict[str, set[str]] = {}
    for path in sorted((ROOT / package / package).rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        where = str(path.relative_to(ROOT))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                m = MODULE_STRING.match(node.value)
                if m and (ROOT / m.group(1) / "package.xml").is_file():
                    names = [node.value]
            for name in names:
                out.setdefault(name.split(".")[0].split(":")[0], set()).add(where)
    return out


def required(package: str) -> tuple[dict[str, set[str]], list[str]]:
    """({dependency key: files needing it}, [unknown third-party modules])."""
    keys: dict[str, set[str]] = {}
    unknown = []
    for module, files in imported(package).items():
        if (module == package or module in sys.stdlib_module_names or module == "__future__"
                or module in NOT_DECLARED):
            continue
        if (ROOT / module / "package.xml").is_file() or module in ROS_MODULES:
            key = module
        elif module in PYTHON_KEYS:
            key = PYTHON_KEYS[module]
        else:
            unknown.append(f"{module} (in {sorted(files)[0]})")
            continue
        keys.setdefault(key, set()).update(files)
    return keys, unknown


def declared(package: str) -> set[str]:
    root = ET.parse(ROOT / package / "package.xml").getroot()
    return {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag)}


@pytest.mark.parametrize("package", python_packages())
def test_each_package_xml_declares_exactly_what_its_code_imports(package):
    needs, unknown = required(package)
    assert not unknown, (f"{package} imports modules this test does not know: {unknown}; "
                         "add them to PYTHON_KEYS with their rosdep key")
    extra = NOT_IMPORTED.get(package, {})
    have = declared(package)
    missing = {k: sorted(v)[0] for k, v in needs.items() if k not in have}
    unused = sorted(have - set(needs) - set(extra))
    assert not missing, f"{package}/package.xml lacks {missing} (dependency: first file using it)"
    assert not unused, f"{package}/package.xml declares {unused}, which its code never imports"


@pytest.mark.parametrize("package", python_packages())
def test_a_package_imports_only_packages_below_it(package):
    assert package in LAYER, f"{package} is in no layer of LAYERS: place it"
    needs, _ = required(package)
    upward = {dep: sorted(files) for dep, files in needs.items()
              if dep in LAYER and LAYER[dep] >= LAYER[package]}
    assert not upward, (f"{package} (layer {LAYER[package]}) imports from its layer or "
                        f"above: {upward}")


def test_every_package_is_placed_and_the_layers_hold_no_stranger():
    packages = {p.parent.name for p in ROOT.glob("*/package.xml")}
    assert packages == set(LAYER), (sorted(packages - set(LAYER)), sorted(set(LAYER) - packages))


def test_the_analysis_and_bag_io_never_import_rclpy():
    """heli_bag and heli_analysis work on a machine without a ROS graph: importing every
    module of them loads neither rclpy nor any ROS message package."""
    modules = [".".join(p.relative_to(ROOT / pkg).with_suffix("").parts)
               for pkg in ("heli_bag", "heli_analysis")
               for p in sorted((ROOT / pkg / pkg).rglob("*.py"))]
    code = ("import importlib, sys\n"
            f"for m in {modules!r}:\n"
            "    importlib.import_module(m.removesuffix('.__init__'))\n"
            "ros = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'heli_msgs'))\n"
            "print(ros)\n"
            "sys.exit(1 if ros else 0)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, f"ROS modules imported: {out.stdout}{out.stderr[-2000:]}"
