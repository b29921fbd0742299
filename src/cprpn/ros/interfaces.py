"""The ROS interfaces the Nav2 server needs and no wheel ships: built here, once, from definitions
kept in the package (``cprpn/ros/definitions/<package>/...``).

Why: ``nav2_msgs`` and ``tf2_msgs`` have no PyPI wheel, but ROS 2's interface generators do. A
definition that matches Nav2 Kilted's field for field gives the same type hashes, so a real Nav2
stack talks to what is built here. ``cprpn ros-interfaces build`` runs the generators (cmake +
ament, as colcon would) into a cache folder keyed by the definitions and the Python version;
:func:`activate` puts the result on ``sys.path`` and ``LD_LIBRARY_PATH`` for this process, so
the node finds it by itself.

The wheels' ``*__rosidl_generator_pyExport.cmake`` files name the wheel builder's Python and
numpy include folders; the generated CMakeLists points every such missing folder at this
interpreter's own (nothing installed is edited).
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from cprpn.errors import ConfigError

DEFINITIONS = Path(__file__).with_name("definitions")
# package -> the message packages its definitions use (all shipped as wheels)
PACKAGES = {
    "tf2_msgs": ("geometry_msgs",),
    "nav2_msgs": ("builtin_interfaces", "geometry_msgs", "nav_msgs", "action_msgs"),
}
VERSIONS = {"tf2_msgs": "0.42.0", "nav2_msgs": "1.4.2"}  # the Kilted releases they mirror
ENV_DIR = "CPRPN_ROS_INTERFACES"  # where the built interfaces live (default: the user's cache)
DONE = "cprpn-interfaces.json"    # written last: a folder without it is not a finished build
PY = f"python{sys.version_info.major}.{sys.version_info.minor}"

_CMAKE = """cmake_minimum_required(VERSION 3.20)
project({name})
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
{finds}
rosidl_generate_interfaces(${{PROJECT_NAME}} {files} DEPENDENCIES {deps})
# the wheels' export files name the wheel builder's Python and numpy headers: use ours
get_property(_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_t IN LISTS _targets)
  get_target_property(_inc ${{_t}} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc)
    set(_fixed "")
    foreach(_d IN LISTS _inc)
      if(NOT EXISTS "${{_d}}" AND _d MATCHES "numpy")
        set(_d "${{CPRPN_NUMPY_INCLUDE}}")
      elseif(NOT EXISTS "${{_d}}" AND _d MATCHES "include/python")
        set(_d "${{CPRPN_PYTHON_INCLUDE}}")
      endif()
      list(APPEND _fixed "${{_d}}")
    endforeach()
    set_target_properties(${{_t}} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${{_fixed}}")
  endif()
endforeach()
ament_package()
"""

_PACKAGE_XML = """<?xml version="1.0"?>
<package format="3">
  <name>{name}</name>
  <version>{version}</version>
  <description>{name} interfaces used by cprpn, generated from cprpn's own definitions</description>
  <maintainer email="cprpn@example.com">cprpn</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
{depends}
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
"""


def definition_files(package: str) -> list[Path]:
    return sorted(p for p in (DEFINITIONS / package).rglob("*") if p.suffix in (".msg", ".action"))


def digest() -> str:
    """What a build depends on: the definitions and this Python (its ABI and headers)."""
    h = hashlib.sha256(f"{sys.version}|{sys.prefix}".encode())
    for pkg in PACKAGES:
        for f in definition_files(pkg):
            h.update(str(f.relative_to(DEFINITIONS)).encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


def default_prefix() -> Path:
    """``$CPRPN_ROS_INTERFACES``, else ``~/.cache/cprpn/ros-interfaces/<digest>``."""
    if os.environ.get(ENV_DIR):
        return Path(os.environ[ENV_DIR])
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "cprpn" / "ros-interfaces" / digest()


def is_built(prefix: Path) -> bool:
    marker = prefix / DONE
    try:
        return json.loads(marker.read_text()).get("digest") == digest()
    except (OSError, ValueError):
        return False


def build(prefix: Path | None = None, *, jobs: int | None = None, force: bool = False,
          log: Callable[[str], None] = print) -> Path:
    """Generate and install every package in :data:`PACKAGES` into ``prefix`` (kept when already
    built from the same definitions, unless ``force``); ConfigError names what is missing."""
    prefix = Path(prefix) if prefix is not None else default_prefix()
    if is_built(prefix) and not force:
        log(f"interfaces already built in {prefix}")
        return prefix
    cmake = shutil.which("cmake")
    if cmake is None:
        raise ConfigError("cprpn ros-interfaces build needs cmake: pip install 'cprpn[ros]'")
    for tool in ("cc", "c++"):
        if shutil.which(tool) is None:
            raise ConfigError(f"cprpn ros-interfaces build needs a C/C++ compiler ({tool} not found)")
    import numpy as np

    prefix.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=prefix.name + ".", dir=prefix.parent))
    env = dict(os.environ, AMENT_PREFIX_PATH=_join(sys.prefix, os.environ.get("AMENT_PREFIX_PATH")),
               CMAKE_PREFIX_PATH=_join(sys.prefix, os.environ.get("CMAKE_PREFIX_PATH")))
    jobs = jobs or os.cpu_count() or 1
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="cprpn-rosidl-") as work:
            for name, deps in PACKAGES.items():
                src, bld = Path(work) / name, Path(work) / f"{name}-build"
                _write_package(src, name, deps)
                log(f"building {name} ({len(definition_files(name))} definitions) ...")
                _run([cmake, "-S", str(src), "-B", str(bld), f"-DCMAKE_INSTALL_PREFIX={staging}",
                      "-DCMAKE_BUILD_TYPE=Release", "-DBUILD_TESTING=OFF",
                      f"-DPython3_EXECUTABLE={sys.executable}",
                      f"-DCPRPN_PYTHON_INCLUDE={sysconfig.get_paths()['include']}",
                      f"-DCPRPN_NUMPY_INCLUDE={np.get_include()}",
                      # the libraries find each other without LD_LIBRARY_PATH
                      "-DCMAKE_INSTALL_RPATH=$ORIGIN:$ORIGIN/../../..",
                      f"-DCMAKE_PREFIX_PATH={staging};{sys.prefix}"], env, name)
                _run([cmake, "--build", str(bld), "-j", str(jobs)], env, name)
                _run([cmake, "--install", str(bld)], env, name)
                env["AMENT_PREFIX_PATH"] = _join(str(staging), env["AMENT_PREFIX_PATH"])
        (staging / DONE).write_text(json.dumps({"digest": digest(), "packages": list(PACKAGES)}))
        if prefix.exists():
            shutil.rmtree(prefix)
        staging.rename(prefix)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    log(f"built {', '.join(PACKAGES)} in {time.perf_counter() - t0:.0f} s into {prefix}")
    return prefix


def _join(first: str, rest: str | None) -> str:
    return first if not rest else f"{first}{os.pathsep}{rest}"


def _write_package(src: Path, name: str, deps: tuple[str, ...]) -> None:
    files = definition_files(name)
    for f in files:
        dst = src / f.relative_to(DEFINITIONS / name)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(f, dst)
    rel = " ".join(f'"{f.relative_to(DEFINITIONS / name).as_posix()}"' for f in files)
    (src / "CMakeLists.txt").write_text(_CMAKE.format(
        name=name, files=rel, deps=" ".join(deps),
        finds="\n".join(f"find_package({d} REQUIRED)" for d in deps)))
    (src / "package.xml").write_text(_PACKAGE_XML.format(
        name=name, version=VERSIONS[name], depends="\n".join(f"  <depend>{d}</depend>" for d in deps)))


def _run(cmd: list[str], env: dict, name: str) -> None:
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        out = [line.strip() for line in (p.stdout + p.stderr).splitlines() if line.strip()]
        first = next((i for i, line in enumerate(out) if "error" in line.lower()), 0)
        why = " ".join(out[first:first + 2]) if out else "no output"
        raise ConfigError(f"building {name} failed ({Path(cmd[0]).name} {cmd[1]}): {why} "
                          f"(missing generator wheels? pip install 'cprpn[ros]')")


def activate(prefix: Path | None = None) -> Path:
    """Make the built interfaces importable in this process (idempotent); ConfigError with the
    command to run when they are not built."""
    prefix = Path(prefix) if prefix is not None else default_prefix()
    if not is_built(prefix):
        raise ConfigError(f"the Nav2 interfaces are not built (looked in {prefix}): run "
                          f"`cprpn ros-interfaces build`")
    site = str(prefix / "lib" / PY / "site-packages")
    if site not in sys.path:
        sys.path.insert(0, site)
    # the rmw dlopens each package's typesupport library by its bare name, which the loader
    # looks up on the LD_LIBRARY_PATH of the process's start; one already loaded is found by
    # name, so load them now by path (their RUNPATH $ORIGIN finds the rest)
    for so in sorted((prefix / "lib").glob("lib*.so")):
        ctypes.CDLL(str(so))
    lib = str(prefix / "lib")  # for child processes
    parts = [p for p in os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    if lib not in parts:
        os.environ["LD_LIBRARY_PATH"] = os.pathsep.join([lib, *parts])
    parts = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if str(prefix) not in parts:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), *parts])
    return prefix


def type_hashes(prefix: Path | None = None) -> dict[str, str]:
    """``{"nav2_msgs/action/ComputePathToPose": "RIHS01_...", ...}`` as the generator wrote them
    (``share/<package>/<kind>/<Name>.json``), every type a file names included."""
    prefix = Path(prefix) if prefix is not None else default_prefix()
    out: dict[str, str] = {}
    for pkg in PACKAGES:
        for f in sorted((prefix / "share" / pkg).glob("*/*.json")):
            for entry in json.loads(f.read_text()).get("type_hashes", []):
                out[entry["type_name"]] = entry["hash_string"]
    return out
