"""Building a C++ shared library on first use: the exact engine's loop (server/learning/native)
and the robot-side runtime's step (cmpdb/runtime/native) share this.

Standard library only, so cmpdb.runtime can build its core without loading MuJoCo. A build
lands in a cache folder under a name keyed by everything that makes the library (sources,
flags, compiler), written to a temporary name and renamed: test workers building at once each
rename a complete library, never a half-written one.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, MutableMapping, Sequence
from pathlib import Path

#: -ffp-contract=off: no fused multiply-adds, so each product rounds as numpy's does.
FLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-pthread", "-ffp-contract=off")
#: Set to 0 to run the numpy paths (the references) even where the cores build.
ENV_SWITCH = "CMPDB_NATIVE"
#: Where built libraries go (default: $XDG_CACHE_HOME/cmpdb/native or ~/.cache/cmpdb/native).
ENV_CACHE = "CMPDB_NATIVE_CACHE"


class NativeUnavailableError(RuntimeError):
    """A core could not be built or loaded (the message says why)."""


def enabled() -> bool:
    """False where CMPDB_NATIVE asks for the numpy path (0, false, no, off)."""
    return os.environ.get(ENV_SWITCH, "1").strip().lower() not in ("0", "false", "no", "off")


def cache_dir() -> Path:
    if os.environ.get(ENV_CACHE):
        return Path(os.environ[ENV_CACHE])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cmpdb" / "native"


def compiler() -> str:
    """$CXX, else g++ or c++ on PATH; raises NativeUnavailableError."""
    found = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if not found:
        raise NativeUnavailableError("no C++ compiler (g++ / c++ / $CXX) on PATH")
    return found


def source_key(files: Iterable[Path], parts: Iterable[str]) -> str:
    """16 hex digits of a hash over the files' bytes and the strings ``parts``."""
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.read_bytes())
    for part in parts:
        digest.update(part.encode())
    return digest.hexdigest()[:16]


def build_library(name: str, command: Sequence[str]) -> Path:
    """The library ``name`` in the cache, built by ``command`` (``-o FILE`` appended) when
    the cache lacks it. A read-only cache (a container's home): /tmp, per user, instead."""
    for folder in (cache_dir(), Path(tempfile.gettempdir()) / f"cmpdb-native-{os.getuid()}"):
        target = folder / name
        if target.exists():
            return target
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{Path(name).stem}-", suffix=".so", dir=folder)
        except OSError:
            continue
        os.close(fd)
        break
    else:
        raise NativeUnavailableError(f"no writable folder for the build ({cache_dir()}, /tmp)")
    try:
        done = subprocess.run(
            [*command, "-o", tmp], capture_output=True, text=True, timeout=300, check=False
        )
        if done.returncode != 0:
            raise NativeUnavailableError(f"{command[0]} failed: {done.stderr.strip()[-2000:]}")
        os.replace(tmp, target)  # atomic: a concurrent loader sees all of it or nothing
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def build_ahead(what: str, build: Callable[[], Path], fallback: str) -> int:
    """The install step's hook (``python -m <package>.native``): build ``what`` now and print
    where it went, or why not and that ``fallback`` runs instead. 0 either way: without a
    compiler the numpy path runs, which is no error."""
    try:
        print(f"{what}: {build()}")
    except NativeUnavailableError as exc:
        print(f"{what} not built ({fallback}): {exc}", file=sys.stderr)
    return 0


def load_once(
    state: MutableMapping[str, object],
    lock: threading.Lock,
    load: Callable[[], ctypes.CDLL],
    log: logging.Logger,
    unavailable: str,
) -> ctypes.CDLL | None:
    """``load()``'s library, loaded at most once per ``state`` (a module's own dict): None where
    it raised, then ``state["why"]`` says why and ``log`` warned once, ``unavailable: why``."""
    with lock:
        if "lib" not in state:
            try:
                state["lib"] = load()
            except (NativeUnavailableError, OSError, subprocess.SubprocessError) as exc:
                state["lib"] = None
                state["why"] = str(exc)
                log.warning("%s: %s", unavailable, exc)
        lib = state["lib"]
    return lib if isinstance(lib, ctypes.CDLL) else None
