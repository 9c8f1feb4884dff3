"""GPR generalization in-process: fit time and cached query latency at 10, 100, 1,000 CMPs.

Synthetic learned CMPs the size of the real ones (30 DMP bases x 3 DOF, 4 joints x 30 TP
bases) over the 4-D ``goal_duration_payload`` query space; every weight, the goal and the
duration vary smoothly with the query. Fits use the defaults (3 restarts; hyperparameters on
a 256-example subset above 256 examples). A query is one ``GprModel.predict`` on the fitted
model, i.e. what a cached ``POST /generalize`` costs before serialisation.
"""

from __future__ import annotations

import gc
import time

import numpy as np

from server.learning.cmp import Cmp
from server.learning.dmp import Dmp
from server.learning.generalize import GOAL_DURATION_PAYLOAD, GprModel
from server.learning.tp import TorquePrimitive

SIZES = (10, 100, 1000)
N_QUERIES = 2000
LO = np.array([-0.2, -0.2, 0.8, 0.0])
HI = np.array([0.2, 0.2, 1.6, 2.0])


def synthetic_cmp(c: np.ndarray) -> Cmp:
    dx, dy, tau_s, payload_kg = c
    i = np.arange(30)[None, :]
    w_dmp = 50 * np.sin(2.5 * dx + 0.2 * i + np.arange(3)[:, None]) * tau_s + 40 * np.cos(2 * dy)
    joints = np.arange(4)[:, None]
    w_tp = 3 * np.sin(3 * dx - 2 * dy + 0.25 * i + joints) / tau_s + payload_kg * (joints + 1)
    y0 = np.array([0.4, 0.0, 0.3])
    return Cmp(
        dmp=Dmp(w=w_dmp, y0=y0, g=y0 + np.array([dx, dy, 0.0]), tau_s=float(tau_s)),
        tp=TorquePrimitive(w=w_tp, tau_s=float(tau_s)),
        c=c,
        metadata={"query_space": GOAL_DURATION_PAYLOAD.name},
    )


def run() -> dict[str, float]:
    rng = np.random.default_rng(0)
    figures: dict[str, float] = {}
    for n in SIZES:
        examples = [synthetic_cmp(c) for c in LO + rng.uniform(size=(n, 4)) * (HI - LO)]
        started = time.perf_counter()
        model = GprModel.fit(examples, GOAL_DURATION_PAYLOAD, seed=0)
        figures[f"gpr_fit_s_{n}"] = time.perf_counter() - started
        queries = LO + rng.uniform(size=(N_QUERIES, 4)) * (HI - LO)
        for query in queries[:20]:  # warm caches and lazy imports
            model.predict(query)
        gc.collect()
        latencies_s = np.empty(N_QUERIES)
        for k, query in enumerate(queries):
            started = time.perf_counter()
            model.predict(query)
            latencies_s[k] = time.perf_counter() - started
        figures[f"gpr_query_p50_ms_{n}"] = float(np.percentile(latencies_s, 50) * 1e3)
        figures[f"gpr_query_p99_ms_{n}"] = float(np.percentile(latencies_s, 99) * 1e3)
    return figures
