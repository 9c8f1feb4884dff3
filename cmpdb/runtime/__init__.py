"""The robot-side runtime of a CMP: eq. 7 with its TP, and the TP's learning (eq. 10-13), per
control step, in the robot's own loop (docs/runtime.md).

    from cmpdb.runtime import CmpRuntime

    runtime = CmpRuntime.from_export("reach.json", tau_max_nm=limits)  # GET .../export
    for k in range(runtime.n_steps):
        tau = runtime.step(k * dt, p, p_dot, J, q, q_dot)  # [N m], to the motors
    weights = runtime.w_nm  # learned during the execution

numpy and the core's value types only (server.learning's DMP, bases and checks): no MuJoCo,
no server, no database. The step's numbers run compiled where g++ builds cmp_step.h's core
(cmpdb.runtime.native, no MuJoCo either), else in numpy; ``CmpRuntime(native=...)`` chooses.
"""

from cmpdb.runtime.controller import DEFAULT_MAX_ERROR_M, CmpRuntime
from cmpdb.runtime.errors import NonFiniteInputError, WatchdogError
from cmpdb.runtime.export import CmpFile, read_export
from cmpdb.runtime.gains import RuntimeGains

__all__ = [
    "DEFAULT_MAX_ERROR_M",
    "CmpFile",
    "CmpRuntime",
    "NonFiniteInputError",
    "RuntimeGains",
    "WatchdogError",
    "read_export",
]
