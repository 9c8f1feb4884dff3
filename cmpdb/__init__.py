"""cmpdb for library users: the service's client and the learning core, in one namespace.

    import cmpdb

    robot = cmpdb.load_robot("coman_arm")
    (plan,) = cmpdb.plans_for(robot, [cmpdb.reach_dmp(robot, [0.14, 0.0, 0.0])])
    with cmpdb.make_engine(robot) as engine:
        (result,) = cmpdb.learn(engine, [plan], config=cmpdb.LearningConfig())

    with cmpdb.CmpdbClient("http://127.0.0.1:8000", api_key=key) as client:
        print(client.list_cmps(robot="coman_arm").count)

    runtime = cmpdb.CmpRuntime.from_export(path, tau_max_nm=limits)  # on the robot
    tau = runtime.step(t, p, p_dot, J, q, q_dot)  # eq. 7 + the TP, learning (docs/runtime.md)

Names resolve on first use (PEP 562): ``import cmpdb`` alone loads neither MuJoCo nor the
client's schemas (about 1.5 s together here), so a script pays only for what it touches.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cmpdb.runtime import CmpRuntime
    from server import __version__
    from server.client import (
        AsyncCmpdbClient,
        CmpdbClient,
        CmpdbError,
        IterationEvent,
        StatusEvent,
    )
    from server.learning.cmp import Cmp
    from server.learning.demos import min_jerk_demo, reach_dmp
    from server.learning.dmp import Dmp
    from server.learning.errors import CmpError, InvalidInputError
    from server.learning.learner import IterationLog, LearningConfig, LearningResult, learn
    from server.learning.robots import Robot, list_robots, load_robot
    from server.learning.sim.factory import make_engine
    from server.learning.sim.plan import ExecutionPlan, plans_for
    from server.learning.tp import TorquePrimitive

#: Public name -> the module that defines it.
_SOURCES = {
    "__version__": "server",
    "AsyncCmpdbClient": "server.client",
    "CmpdbClient": "server.client",
    "CmpdbError": "server.client",
    "IterationEvent": "server.client",
    "StatusEvent": "server.client",
    "Cmp": "server.learning.cmp",
    "CmpRuntime": "cmpdb.runtime",
    "Dmp": "server.learning.dmp",
    "CmpError": "server.learning.errors",
    "InvalidInputError": "server.learning.errors",
    "IterationLog": "server.learning.learner",
    "LearningConfig": "server.learning.learner",
    "LearningResult": "server.learning.learner",
    "learn": "server.learning.learner",
    "make_engine": "server.learning.sim.factory",
    "min_jerk_demo": "server.learning.demos",
    "plans_for": "server.learning.sim.plan",
    "reach_dmp": "server.learning.demos",
    "Robot": "server.learning.robots",
    "list_robots": "server.learning.robots",
    "load_robot": "server.learning.robots",
    "ExecutionPlan": "server.learning.sim.plan",
    "TorquePrimitive": "server.learning.tp",
}

__all__ = [
    "AsyncCmpdbClient",
    "Cmp",
    "CmpError",
    "CmpRuntime",
    "CmpdbClient",
    "CmpdbError",
    "Dmp",
    "ExecutionPlan",
    "InvalidInputError",
    "IterationEvent",
    "IterationLog",
    "LearningConfig",
    "LearningResult",
    "Robot",
    "StatusEvent",
    "TorquePrimitive",
    "__version__",
    "learn",
    "list_robots",
    "load_robot",
    "make_engine",
    "min_jerk_demo",
    "plans_for",
    "reach_dmp",
]


def __getattr__(name: str) -> Any:
    try:
        source = _SOURCES[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(source), name)
    globals()[name] = value  # the next lookup skips this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
