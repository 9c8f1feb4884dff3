"""The exact engine's per-step loop compiled (``cmp_loop.cc``), built on first use.

``core()`` gives the loaded library, or None where it cannot be had: CMPDB_NATIVE=0 asks for
the numpy path, or no C++ compiler / a failed build (then ONE warning says so, and the
engine runs its numpy loop, the reference this core is tested against).

The build links against the libmujoco of the installed ``mujoco`` wheel (its headers ship in
it) and lands in a cache folder keyed by the source, the MuJoCo version and the compiler
flags, written to a temporary name and renamed: test workers building at once each rename a
complete library, never a half-written one. ``python -m server.learning.native`` builds it
ahead (the Makefile's install step does).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import mujoco

from server.learning.native.layout import CmpGroup

LOG = logging.getLogger(__name__)
SOURCE = Path(__file__).with_name("cmp_loop.cc")
#: -ffp-contract=off: no fused multiply-adds, so each product rounds as numpy's does.
FLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-pthread", "-ffp-contract=off")
#: Set to 0 to run the numpy loop (the reference path) even where the core builds.
ENV_SWITCH = "CMPDB_NATIVE"
#: Where the built library goes (default: $XDG_CACHE_HOME/cmpdb or ~/.cache/cmpdb).
ENV_CACHE = "CMPDB_NATIVE_CACHE"

_lock = threading.Lock()
_state: dict[str, object] = {}


class NativeUnavailableError(RuntimeError):
    """The core could not be built or loaded (the message says why)."""


def enabled() -> bool:
    """False where CMPDB_NATIVE asks for the numpy path (0, false, no, off)."""
    return os.environ.get(ENV_SWITCH, "1").strip().lower() not in ("0", "false", "no", "off")


def _mujoco_dir() -> Path:
    return Path(mujoco.__file__).parent


def _library_file() -> Path:
    found = sorted(_mujoco_dir().glob("libmujoco.so*"))
    if not found:
        raise NativeUnavailableError(f"no libmujoco.so in {_mujoco_dir()}")
    return found[-1]


def cache_dir() -> Path:
    if os.environ.get(ENV_CACHE):
        return Path(os.environ[ENV_CACHE])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cmpdb" / "native"


def _key(compiler: str, library: Path) -> str:
    digest = hashlib.sha256(SOURCE.read_bytes())
    for part in (mujoco.__version__, str(library), compiler, *FLAGS):
        digest.update(part.encode())
    return digest.hexdigest()[:16]


def build() -> Path:
    """The built library's path, compiling it if the cache does not hold it yet."""
    compiler = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if not compiler:
        raise NativeUnavailableError("no C++ compiler (g++ / c++ / $CXX) on PATH")
    library = _library_file()
    name = f"cmp_loop-{_key(compiler, library)}.so"
    # A read-only cache (a container's home): the temporary folder, per user, instead.
    for folder in (cache_dir(), Path(tempfile.gettempdir()) / f"cmpdb-native-{os.getuid()}"):
        target = folder / name
        if target.exists():
            return target
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".cmp_loop-", suffix=".so", dir=folder)
        except OSError:
            continue
        os.close(fd)
        break
    else:
        raise NativeUnavailableError(f"no writable folder for the build ({cache_dir()}, /tmp)")
    command = [
        compiler,
        *FLAGS,
        f"-I{_mujoco_dir() / 'include'}",
        str(SOURCE),
        "-o",
        tmp,
        str(library),
        f"-Wl,-rpath,{library.parent}",
    ]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
        if done.returncode != 0:
            raise NativeUnavailableError(f"{compiler} failed: {done.stderr.strip()[-2000:]}")
        os.replace(tmp, target)  # atomic: a concurrent loader sees all of it or nothing
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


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
    with _lock:
        if "lib" not in _state:
            try:
                _state["lib"] = load()
            except (NativeUnavailableError, OSError, subprocess.SubprocessError) as exc:
                _state["lib"] = None
                LOG.warning("native CMP loop unavailable, the exact engine runs numpy: %s", exc)
        lib = _state["lib"]
    return lib if isinstance(lib, ctypes.CDLL) else None
