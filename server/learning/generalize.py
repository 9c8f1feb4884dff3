"""Statistical generalization of CMPs (paper §III, eq. 15-16): the public entry point.

    model = GprModel.fit(learned_cmps, GOAL_OFFSET_2D)       # eq. 16: c -> [w_q, w_tau, ...]
    estimate = model.predict([0.1, 0.05])                     # Generalization(cmp, std, ...)
    model = model.updated(added=[new_cmp], removed=[3])       # no refit (None: refit instead)
    cache = GprCache()                                        # per (robot, space, db version)
    model = cache.get_from("coman_arm", GOAL_OFFSET_2D, version, source)  # updates, refits

Exact eq. 16 up to ``EXACT_MAX_EXAMPLES`` examples, local GPR on each query's nearest
examples above. The implementation lives in :mod:`server.learning.gpr` (space, layout, hyper,
state, posterior + exact + local, model, source, cache).
"""

from server.learning.gpr.cache import REFIT_GROWTH, GprCache
from server.learning.gpr.hyper import KernelParams
from server.learning.gpr.layout import CmpStd, OutputLayout
from server.learning.gpr.model import PRIOR_STD, Generalization, GprModel
from server.learning.gpr.source import ExampleSource
from server.learning.gpr.space import (
    GOAL_DURATION_PAYLOAD,
    GOAL_OFFSET_2D,
    GOAL_OFFSET_3D,
    KNOWN_SPACES,
    QUERY_SPACE_KEY,
    START_GOAL,
    QuerySpace,
    space_for,
)
from server.learning.gpr.state import EXACT_MAX_EXAMPLES, FitState

__all__ = [
    "EXACT_MAX_EXAMPLES",
    "GOAL_DURATION_PAYLOAD",
    "GOAL_OFFSET_2D",
    "GOAL_OFFSET_3D",
    "KNOWN_SPACES",
    "PRIOR_STD",
    "QUERY_SPACE_KEY",
    "REFIT_GROWTH",
    "START_GOAL",
    "CmpStd",
    "ExampleSource",
    "FitState",
    "Generalization",
    "GprCache",
    "GprModel",
    "KernelParams",
    "OutputLayout",
    "QuerySpace",
    "space_for",
]
