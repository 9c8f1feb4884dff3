"""The runtime's compiled step (``cmp_runtime.cc`` over ``cmp_step.h``), built on first use.

``core()`` gives the loaded library, or None where it cannot be had: CMPDB_NATIVE=0 asks for
numpy, or no C++ compiler / a failed build (then ONE warning says so, and ``CmpRuntime`` steps
in numpy, the reference the compiled step is tested against). No MuJoCo: the library links
nothing but the C++ runtime, and this module imports the standard library only (the build
itself is server/learning/cxx.py's, shared with the exact engine's loop). ``python -m
cmpdb.runtime.native`` builds it ahead (the Makefile's install step does).

``cmp_step.h`` is also the header a C++ robot loop includes to run a CMP without Python
(docs/runtime.md).
"""

from __future__ import annotations

import ctypes
import logging
import threading
from pathlib import Path

from server.learning.cxx import (
    FLAGS,
    NativeUnavailableError,
    build_library,
    compiler,
    enabled,
    load_once,
    source_key,
)

__all__ = [
    "HEADER",
    "NativeUnavailableError",
    "RuntimeArgs",
    "build",
    "compiler",
    "core",
    "load",
]

LOG = logging.getLogger(__name__)
SOURCE = Path(__file__).with_name("cmp_runtime.cc")
HEADER = Path(__file__).with_name("cmp_step.h")
#: cmp::RuntimeFlags of cmp_step.h.
LEARN, SPRING_READY, BAD_INPUT, DIVERGED, SATURATED = 1, 2, 4, 8, 16

_lock = threading.Lock()
_state: dict[str, object] = {}

_i, _d, _p = ctypes.c_int, ctypes.c_double, ctypes.c_void_p


class RuntimeArgs(ctypes.Structure):
    """cmp::RuntimeArgs of cmp_step.h, field by field (pointers as addresses)."""

    _fields_ = [
        ("n_joints", _i),
        ("n_basis", _i),
        ("anti_windup", _i),
        ("nullspace", _i),
        ("kp_n_per_m", _d),
        ("kd_ns_per_m", _d),
        ("kn_nms_per_rad", _d),
        ("ki", _d),
        ("kq_nm_per_rad", _d),
        ("alpha_t", _d),
        ("beta_t", _d),
        ("lam", _d),
        ("rate_per_s", _d),
        ("pinv_damping_m2", _d),
        ("tau_max_nm", _p),
        ("W", _p),
        ("Q", _p),
        ("gain_scale", _p),
        ("p_m", _p),
        ("p_dot_m_s", _p),
        ("J", _p),
        ("q_rad", _p),
        ("q_dot_rad_s", _p),
        ("p_dot_prev_m_s", _p),
        ("kq_q_rest_nm", _p),
        ("tau_nm", _p),
        ("scratch", _p),
        ("error_m", _d),
    ]


def build() -> Path:
    """The built library's path, compiling it if the cache does not hold it yet."""
    cxx = compiler()
    key = source_key((SOURCE, HEADER), (cxx, *FLAGS))
    command = [cxx, *FLAGS, f"-I{HEADER.parent}", str(SOURCE)]
    return build_library(f"cmp_runtime-{key}.so", command)


def load() -> ctypes.CDLL:
    """Build if needed and load; raises NativeUnavailableError."""
    path = build()
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        raise NativeUnavailableError(f"cannot load {path}: {exc}") from exc
    lib.cmp_runtime_args_size.restype = ctypes.c_int
    # args, row, psi_n, psi, decay, mode, max_error_m
    lib.cmp_runtime_step.argtypes = [_p, _p, _p, _p, _p, _i, _d]
    lib.cmp_runtime_step.restype = ctypes.c_int
    if lib.cmp_runtime_args_size() != ctypes.sizeof(RuntimeArgs):
        raise NativeUnavailableError("cmp_step.h's RuntimeArgs and its mirror here differ")
    return lib


def core(*, respect_switch: bool = True) -> ctypes.CDLL | None:
    """The loaded library, or None (CMPDB_NATIVE=0, or it cannot be built: warned once).

    ``respect_switch`` False: the library even under CMPDB_NATIVE=0 (a runtime that asks for
    it by name)."""
    if respect_switch and not enabled():
        return None
    return load_once(
        _state, _lock, load, LOG, "compiled runtime step unavailable, CmpRuntime runs numpy"
    )


def why_unavailable() -> str:
    """Why ``core()`` gave None (after it did)."""
    if "why" in _state:
        return str(_state["why"])
    return "CMPDB_NATIVE=0" if not enabled() else "not loaded yet"
