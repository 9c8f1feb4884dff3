"""LAPACK's Cholesky factor and inverse (dpotrf, dpotri) without holding the GIL.

scipy's ``scipy.linalg.lapack`` wrappers hold the GIL for the whole call, so a fit's starts
(``hyper.fit_hyperparameters``) cannot overlap on two threads: at n = 199 potri alone is a
quarter of a likelihood evaluation. ``scipy.linalg.cython_lapack`` exports the same LAPACK
routines (scipy's own OpenBLAS) as C function pointers for Cython; ctypes calls them and
releases the GIL for the duration, as it does for every foreign call.

The routines, the inputs and the memory layout are those of the f2py wrappers, so the
results are bit-identical to ``dpotrf(K, lower=1, clean=1)`` and ``dpotri(L, lower=1)``
(tests/learning/test_gpr_lapack.py). Where a scipy build exports no such pointer, the f2py
wrappers are used instead, with the same results, and ``releases_gil`` says so: a fit's starts
then stay on one thread.
"""

from __future__ import annotations

import ctypes
import logging
from collections.abc import Callable
from functools import cache

import numpy as np
import scipy.linalg.cython_lapack as cython_lapack
from scipy.linalg import lapack as f2py_lapack

from server.learning.validation import FloatArray

_c_int_p = ctypes.POINTER(ctypes.c_int)
_c_double_p = ctypes.POINTER(ctypes.c_double)
# void dpotrf/dpotri(char *uplo, int *n, double *a, int *lda, int *info), Fortran order
_SIGNATURE = ctypes.CFUNCTYPE(None, ctypes.c_char_p, _c_int_p, _c_double_p, _c_int_p, _c_int_p)


# Prototypes of our own: setting restype on ctypes.pythonapi's shared ones would change them
# for every other user in the process.
_capsule_name = ctypes.PYFUNCTYPE(ctypes.c_char_p, ctypes.py_object)(
    ("PyCapsule_GetName", ctypes.pythonapi)
)
_capsule_pointer = ctypes.PYFUNCTYPE(ctypes.c_void_p, ctypes.py_object, ctypes.c_char_p)(
    ("PyCapsule_GetPointer", ctypes.pythonapi)
)
logger = logging.getLogger(__name__)


def c_pointer(module: object, name: str) -> int:
    """The address of routine ``name`` that scipy's ``cython_lapack`` or ``cython_blas``
    ``module`` exports for Cython; raises KeyError, TypeError or ValueError where it has none."""
    capsule = getattr(module, "__pyx_capi__", {})[name]
    address = _capsule_pointer(capsule, _capsule_name(capsule))
    if not address:
        raise ValueError(f"a null pointer for {name}")
    return int(address)


@cache
def _routine(name: str) -> Callable[..., None] | None:
    """The C entry of LAPACK ``name``, or None where this scipy build exports none."""
    try:
        return _SIGNATURE(c_pointer(cython_lapack, name))
    except (KeyError, TypeError, ValueError) as error:
        logger.warning(
            "scipy exports no C pointer for LAPACK %s (%s): GPR fits hold the GIL in it and "
            "run their starts one after the other",
            name,
            error,
        )
        return None


def releases_gil() -> bool:
    """Whether ``cholesky_lower`` and ``inverse_from_cholesky`` leave the GIL free."""
    return _routine("dpotrf") is not None and _routine("dpotri") is not None


@cache
def _upper_offsets(n: int) -> np.ndarray:
    """Memory offsets of the strict upper triangle of a Fortran-ordered (n, n) array."""
    rows, columns = np.triu_indices(n, k=1)
    return rows + n * columns


def _call(name: str, a: FloatArray) -> int:
    """LAPACK ``name`` with uplo 'L' on the Fortran-ordered square ``a``, in place: info."""
    routine = _routine(name)
    if routine is None:
        result, info = getattr(f2py_lapack, name)(a, lower=1)
        a[...] = result
        return int(info)
    n, info_c = ctypes.c_int(a.shape[0]), ctypes.c_int(0)
    routine(b"L", n, a.ctypes.data_as(_c_double_p), n, info_c)
    return info_c.value


def _work_array(a: FloatArray, overwrite: bool) -> FloatArray:
    if overwrite and a.dtype == np.float64 and a.flags.f_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="F", copy=True)


def cholesky_lower(K: FloatArray, *, overwrite: bool = False) -> tuple[FloatArray, int]:
    """(L, info): the lower Cholesky factor of the symmetric ``K`` Shape (n, n), its upper
    triangle zero, Fortran-ordered; info != 0 where K is not positive definite.
    ``overwrite``: factor a Fortran-ordered float64 ``K`` in place (no copy)."""
    L = _work_array(K, overwrite)
    info = _call("dpotrf", L)
    L.reshape(-1, order="F")[_upper_offsets(L.shape[0])] = 0.0  # a view: L is Fortran-ordered
    return L, info


def inverse_from_cholesky(L: FloatArray, *, overwrite: bool = False) -> tuple[FloatArray, int]:
    """(K^-1's lower triangle, info) from ``cholesky_lower``'s L; the upper triangle is L's
    (zero), as ``dpotri(L, lower=1)`` returns it. ``overwrite``: in place, as above."""
    K_inv = _work_array(L, overwrite)
    return K_inv, _call("dpotri", K_inv)
