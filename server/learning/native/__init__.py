"""The exact engine's per-step loop compiled (``cmp_loop.cc``), built on first use.

``core()`` gives the loaded library, or None where it cannot be had: CMPDB_NATIVE=0 asks for
the numpy path, or no C++ compiler / a failed build (then ONE warning says so, and the
engine runs its numpy loop, the reference this core is tested against).

The build links against the libmujoco of the installed ``mujoco`` wheel (its headers ship in
it) and includes the per-step CMP math of ``cmpdb/runtime/native/cmp_step.h``, which the
robot-side runtime's compiled step shares; it lands in a cache folder keyed by both sources,
the MuJoCo version and the compiler flags (server/learning/cxx.py: built under a temporary
name and renamed). ``python -m server.learning.native`` builds it ahead (the Makefile's
install step does).
"""

from __future__ import annotations

import ctypes
import importlib.util
import logging
import threading
from pathlib import Path

import mujoco

from server.learning.cxx import (
    ENV_CACHE,
    ENV_SWITCH,
    FLAGS,
    NativeUnavailableError,
    build_library,
    cache_dir,
    compiler,
    enabled,
    load_once,
    source_key,
)
from server.learning.native.layout import CmpGroup

__all__ = [
    "ENV_CACHE",
    "ENV_SWITCH",
    "FLAGS",
    "NativeUnavailableError",
    "build",
    "cache_dir",
    "core",
    "enabled",
    "load",
]

LOG = logging.getLogger(__name__)


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:  # build() then says it is missing
        return Path(__file__).resolve().parents[3] / name
    return Path(next(iter(spec.submodule_search_locations)))


SOURCE = Path(__file__).with_name("cmp_loop.cc")
#: The per-step CMP math, shared with cmpdb.runtime's compiled step: in the cmpdb package,
#: found without importing it (a checkout and a wheel both hold it).
HEADER = _package_dir("cmpdb") / "runtime" / "native" / "cmp_step.h"

_lock = threading.Lock()
_state: dict[str, object] = {}


def _mujoco_dir() -> Path:
    return Path(mujoco.__file__).parent


def _library_file() -> Path:
    found = sorted(_mujoco_dir().glob("libmujoco.so*"))
    if not found:
        raise NativeUnavailableError(f"no libmujoco.so in {_mujoco_dir()}")
    return found[-1]


def build() -> Path:
    """The built library's path, compiling it if the cache does not hold it yet."""
    cxx = compiler()
    library = _library_file()
    if not HEADER.is_file():
        raise NativeUnavailableError(f"no {HEADER.name} at {HEADER.parent}")
    key = source_key((SOURCE, HEADER), (mujoco.__version__, str(library), cxx, *FLAGS))
    command = [
        cxx,
        *FLAGS,
        f"-I{_mujoco_dir() / 'include'}",
        f"-I{HEADER.parent}",
        str(SOURCE),
        str(library),
        f"-Wl,-rpath,{library.parent}",
    ]
    return build_library(f"cmp_loop-{key}.so", command)


def load() -> ctypes.CDLL:
    """Build if needed and load; raises NativeUnavailableError."""
    path = build()
    try:
        lib = ctypes.CDLL(str(path))  # CDLL releases the GIL during each call
    except OSError as exc:
        raise NativeUnavailableError(f"cannot load {path}: {exc}") from exc
    lib.cmp_group_size.restype = ctypes.c_int
    lib.cmp_mujoco_version.restype = ctypes.c_int
    lib.cmp_run_group.argtypes = [ctypes.POINTER(CmpGroup)]
    lib.cmp_run_group.restype = None
    if lib.cmp_group_size() != ctypes.sizeof(CmpGroup):
        raise NativeUnavailableError("cmp_loop.cc's CmpGroup and layout.py's mirror differ")
    if lib.cmp_mujoco_version() != mujoco.mj_version():
        raise NativeUnavailableError(
            f"built against MuJoCo {lib.cmp_mujoco_version()}, runs {mujoco.mj_version()}"
        )
    return lib


def core(*, respect_switch: bool = True) -> ctypes.CDLL | None:
    """The loaded core, or None (CMPDB_NATIVE=0, or it cannot be built: warned once).

    ``respect_switch`` False: the core even under CMPDB_NATIVE=0 (an engine that asks for
    it by name, as the test of both loops does)."""
    if respect_switch and not enabled():
        return None
    return load_once(
        _state, _lock, load, LOG, "native CMP loop unavailable, the exact engine runs numpy"
    )
