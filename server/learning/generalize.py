"""Statistical generalization of CMPs (paper §III, eq. 15-16): the public entry point.

    model = GprModel.fit(learned_cmps, GOAL_OFFSET_2D)       # eq. 16: c -> [w_q, w_tau, ...]
    estimate = model.predict([0.1, 0.05])                     # Generalization(cmp, std, ...)
    cache = GprCache()                                        # per (robot, space, db version)
    model = cache.get("coman_arm", GOAL_OFFSET_2D, version, load_examples)

The implementation lives in :mod:`server.learning.gpr` (space, layout, hyper, model, cache).
"""

from server.learning.gpr.cache import GprCache
from server.learning.gpr.hyper import KernelParams
from server.learning.gpr.layout import CmpStd, OutputLayout
from server.learning.gpr.model import PRIOR_STD, Generalization, GprModel
from server.learning.gpr.space import (
    GOAL_DURATION_PAYLOAD,
    GOAL_OFFSET_2D,
    GOAL_OFFSET_3D,
    QUERY_SPACE_KEY,
    QuerySpace,
)

__all__ = [
    "GOAL_DURATION_PAYLOAD",
    "GOAL_OFFSET_2D",
    "GOAL_OFFSET_3D",
    "PRIOR_STD",
    "QUERY_SPACE_KEY",
    "CmpStd",
    "Generalization",
    "GprCache",
    "GprModel",
    "KernelParams",
    "OutputLayout",
    "QuerySpace",
]
