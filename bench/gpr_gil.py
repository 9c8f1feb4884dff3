"""How free the GIL stays while a GPR fit's LAPACK calls run (``server/learning/gpr/lapack.py``).

A fit's starts overlap on two threads only if dpotrf and dpotri leave the GIL free. A worker
thread runs one call on an (N, N) kernel matrix, and the main thread counts its loop turns
while the worker's flag is up. Plain list stores raise and lower the flag right around the
call, and Python never hands the GIL over at a store. The switch interval is
SWITCH_INTERVAL_S while it counts. So a call that holds the GIL leaves the main thread about
one interval of turns where the worker enters and leaves it. A call that releases the GIL
leaves it as many turns as the cores allow. Each figure is the median of ROUNDS, with ours
and scipy's interleaved:

- ``gpr_lapack_main_mhz_ours``: the main thread's turns per second [MHz] beside ours (the
  slower of dpotrf and dpotri);
- ``gpr_lapack_main_mhz_scipy``: the same beside scipy's f2py ``dpotri``, which holds the GIL;
- ``gpr_lapack_gil_free_ratio``: the first over the second.
"""

from __future__ import annotations

import statistics
import sys
import threading
import time
from collections.abc import Callable

import numpy as np
from scipy.linalg.lapack import dpotri
from threadpoolctl import threadpool_limits

from server.learning.gpr.lapack import cholesky_lower, inverse_from_cholesky

#: Kernel matrix size: each call takes about 0.3 s here on one BLAS thread.
N = 3000
ROUNDS = 5
#: While turns are counted [s]. At Python's default of 5 ms, one interval is a sixtieth of a
#: 0.3 s call.
SWITCH_INTERVAL_S = 1e-4


def turns_inside_hz(call: Callable[[], object]) -> float:
    """Loop turns per second the main thread makes while another thread is inside ``call``."""
    inside = [False]
    took_s: list[float] = []

    def run_call() -> None:
        started = time.perf_counter()
        inside[0] = True
        call()
        inside[0] = False
        took_s.append(time.perf_counter() - started)

    worker = threading.Thread(target=run_call)
    worker.start()
    turns = 0
    while worker.is_alive():
        if inside[0]:
            turns += 1
    worker.join()
    return turns / took_s[0]


def run() -> dict[str, float]:
    x = np.linspace(0.0, 1.0, N)
    K = np.exp(-0.5 * (x[:, None] - x[None, :]) ** 2 / 0.1**2) + 1e-2 * np.eye(N)
    L, _ = cholesky_lower(K)
    L_fortran = np.asfortranarray(L)
    ours_hz: list[float] = []
    scipys_hz: list[float] = []
    interval_s = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        with threadpool_limits(1, user_api="blas"):
            for _ in range(ROUNDS):
                ours_hz.append(
                    min(
                        turns_inside_hz(lambda: cholesky_lower(K)),
                        turns_inside_hz(lambda: inverse_from_cholesky(L)),
                    )
                )
                scipys_hz.append(turns_inside_hz(lambda: dpotri(L_fortran, lower=1)))
    finally:
        sys.setswitchinterval(interval_s)
    ours, scipys = statistics.median(ours_hz), statistics.median(scipys_hz)
    return {
        "gpr_lapack_main_mhz_ours": ours / 1e6,
        "gpr_lapack_main_mhz_scipy": scipys / 1e6,
        "gpr_lapack_gil_free_ratio": ours / scipys,
    }
