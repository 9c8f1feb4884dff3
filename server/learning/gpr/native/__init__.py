"""The GPR fit's likelihood compiled (``likelihood.cc``), built on first use.

``CompiledLikelihood`` is ``hyper.SharedLikelihood``'s interface over one C++ call per
evaluation: the kernel, LAPACK's Cholesky factor and inverse, A = K^-1 Y, A A^T and the
gradient's sums, all with the GIL released, so a fit's starts overlap on threads at any size.
It agrees with ``SharedLikelihood`` to rounding (tests/learning/test_gpr_native.py).

``core()`` gives the loaded library, or None where it cannot be had: CMPDB_NATIVE=0 asks for
numpy, no C++ compiler, a failed build, or a scipy that exports no C pointers for its BLAS and
LAPACK (then ONE warning says so, and fits evaluate ``SharedLikelihood``, the reference). The
library links nothing: it calls scipy's own OpenBLAS through those pointers, so the thread
limits of ``gpr.threads`` hold for it. ``python -m server.learning.gpr.native`` builds it
ahead (the Makefile's install step does).
"""

from __future__ import annotations

import ctypes
import logging
import threading
from pathlib import Path

import numpy as np
import scipy.linalg.cython_blas as cython_blas
import scipy.linalg.cython_lapack as cython_lapack

from server.learning.cxx import (
    FLAGS,
    NativeUnavailableError,
    build_library,
    compiler,
    enabled,
    load_once,
    source_key,
)
from server.learning.gpr.lapack import c_pointer
from server.learning.validation import FloatArray

__all__ = ["CompiledLikelihood", "NativeUnavailableError", "build", "core"]

LOG = logging.getLogger(__name__)
SOURCE = Path(__file__).with_name("likelihood.cc")
_p, _i, _d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double

_lock = threading.Lock()
_state: dict[str, object] = {}
#: The entries the loaded library is called with; the C side reads them on every call.
_blas: list[GprBlas] = []


class GprBlas(ctypes.Structure):
    """CmpGprBlas of likelihood.cc: scipy's BLAS / LAPACK entries, as addresses."""

    _fields_ = [("dpotrf", _p), ("dpotri", _p), ("dsymm", _p), ("dsyrk", _p)]


def build() -> Path:
    """The built library's path, compiling it if the cache does not hold it yet."""
    cxx = compiler()
    key = source_key((SOURCE,), (cxx, *FLAGS))
    return build_library(f"cmp_gpr-{key}.so", [cxx, *FLAGS, str(SOURCE)])


def _scipy_blas() -> GprBlas:
    try:
        return GprBlas(
            dpotrf=c_pointer(cython_lapack, "dpotrf"),
            dpotri=c_pointer(cython_lapack, "dpotri"),
            dsymm=c_pointer(cython_blas, "dsymm"),
            dsyrk=c_pointer(cython_blas, "dsyrk"),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise NativeUnavailableError(f"scipy exports no C pointer for {exc}") from exc


def load() -> ctypes.CDLL:
    """Build if needed and load; raises NativeUnavailableError."""
    blas = _scipy_blas()
    path = build()
    try:
        lib = ctypes.CDLL(str(path))  # CDLL releases the GIL during each call
    except OSError as exc:
        raise NativeUnavailableError(f"cannot load {path}: {exc}") from exc
    lib.cmp_gpr_blas_size.restype = _i
    # blas, n, dims, P, squared, y, s (or NULL), theta, jitter, lml, gradient
    lib.cmp_gpr_log_likelihood.argtypes = [_p, _i, _i, _i, _p, _p, _p, _p, _d, _p, _p]
    lib.cmp_gpr_log_likelihood.restype = _i
    if lib.cmp_gpr_blas_size() != ctypes.sizeof(GprBlas):
        raise NativeUnavailableError("likelihood.cc's CmpGprBlas and its mirror here differ")
    _blas[:] = [blas]
    return lib


def core(*, respect_switch: bool = True) -> ctypes.CDLL | None:
    """The loaded library, or None (CMPDB_NATIVE=0, or it cannot be had: warned once).

    ``respect_switch`` False: the library even under CMPDB_NATIVE=0 (the tests of both)."""
    if respect_switch and not enabled():
        return None
    return load_once(
        _state, _lock, load, LOG, "compiled GPR likelihood unavailable, fits evaluate numpy"
    )


class CompiledLikelihood:
    """log p(Y | X, theta) and its gradient in theta (log s^2, log l Shape (K,), log n^2) for
    fixed normalised ``X`` Shape (n, K) and ``Y`` Shape (n, P), through likelihood.cc.

    Calling it returns (-inf, zeros) where K is not positive definite, as
    ``SharedLikelihood`` does. Raises NativeUnavailableError where the library cannot be had.
    """

    #: Each call works in its own thread's buffers: a fit may evaluate it from several threads.
    thread_safe = True

    def __init__(
        self, X: FloatArray, Y: FloatArray, *, jitter: float, by_gram: bool | None = None
    ) -> None:
        """``jitter``: added to K's diagonal on top of the white kernel (``hyper.JITTER``).
        ``by_gram``: form K^-1 Y Y^T K^-1 from S = Y Y^T (4 n^3 flops) rather than from Y
        (3 n^2 P); None: whichever is fewer (4 n < 3 P). Both agree to rounding."""
        lib = core(respect_switch=False)
        if lib is None:
            raise NativeUnavailableError(str(_state.get("why", "not loaded")))
        self._call = lib.cmp_gpr_log_likelihood
        self._blas = ctypes.addressof(_blas[0])
        n, self._dims = X.shape
        difference = X[:, None, :] - X[None, :, :]
        self._squared = np.ascontiguousarray(np.moveaxis(difference**2, -1, 0), dtype=float)
        self._Y = np.asfortranarray(Y, dtype=float)
        self._n, self._P = self._Y.shape
        if self._n != n:
            raise ValueError(f"X has {n} rows and Y {self._n}")
        self._jitter = float(jitter)
        if by_gram is None:
            by_gram = 4 * self._n < 3 * self._P
        self._gram = np.asfortranarray(self._Y @ self._Y.T) if by_gram else None
        self.by_gram = bool(by_gram)

    def __call__(self, theta: FloatArray) -> tuple[float, FloatArray]:
        theta = np.ascontiguousarray(theta, dtype=float)
        gradient = np.empty_like(theta)
        lml = ctypes.c_double()
        info = self._call(
            self._blas,
            self._n,
            self._dims,
            self._P,
            self._squared.ctypes.data,
            self._Y.ctypes.data,
            None if self._gram is None else self._gram.ctypes.data,
            theta.ctypes.data,
            self._jitter,
            ctypes.addressof(lml),
            gradient.ctypes.data,
        )
        if info != 0:
            return -np.inf, np.zeros_like(theta)
        return lml.value, gradient
