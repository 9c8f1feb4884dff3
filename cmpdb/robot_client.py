"""A robot client of a hardware job (issue 24), and the hardware stand-in it drives.

``run_robot_client`` claims a hardware job and runs its executions until it ends: for each,
it fetches what to run (the CMP, the TP weights, the gains and e_c), runs it in its own
loop through ``cmpdb.runtime`` (eq. 7, and eq. 10-13 at every step when the job learns on
the robot), and posts the log. It talks to the service only over HTTP, through
``server.client``. Its "robot" is ``StandInArm``: a MuJoCo arm of the job's robot with a
mismatch the service does not know (``server.learning.sim.mismatch``); a real robot's
client would put its own I/O where ``run_execution`` steps the simulation.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np

from cmpdb.runtime import CmpRuntime, RuntimeGains
from server.client import CmpdbClient
from server.learning.robots import load_robot
from server.learning.sim.mismatch import MismatchedArm
from server.learning.validation import FloatArray

#: A POST lost to the network is sent again this many times (the service stores it once).
POST_ATTEMPTS = 4


@dataclass(frozen=True)
class ExecutionLog:
    """One execution, every step: ``times_s`` (L,), ``p_m``, ``p_d_m`` (L, 3), ``q``,
    ``q_dot``, ``tau_nm`` (L, M), ``contact_force_n`` (L,); ``e_p`` [m] of eq. 14."""

    times_s: FloatArray
    p_m: FloatArray
    p_d_m: FloatArray
    q: FloatArray
    q_dot: FloatArray
    tau_nm: FloatArray
    contact_force_n: FloatArray
    e_p: float
    w_end: FloatArray

    def body(self, claim: str, sequence: int) -> dict[str, Any]:
        return {
            "claim": claim,
            "sequence": sequence,
            "times_s": self.times_s.tolist(),
            "p_m": self.p_m.tolist(),
            "p_d_m": self.p_d_m.tolist(),
            "e_p": self.e_p,
            "w_end": self.w_end.tolist(),
            "q": self.q.tolist(),
            "q_dot": self.q_dot.tolist(),
            "tau_nm": self.tau_nm.tolist(),
            "contact_force_n": self.contact_force_n.tolist(),
        }


def run_execution(arm: MismatchedArm, runtime: CmpRuntime, q0_rad: FloatArray) -> ExecutionLog:
    """One execution from rest at ``q0_rad``: L control steps of the runtime on the arm."""
    runtime.new_execution()
    arm.reset(q0_rad)
    L, M, dt = runtime.n_steps, runtime.tau_max_nm.size, arm.timestep_s
    times = np.arange(L, dtype=np.float64) * dt
    p_rec, q_rec, qd_rec = np.empty((L, 3)), np.empty((L, M)), np.empty((L, M))
    tau_rec, force = np.empty((L, M)), np.zeros(L)
    for k in range(L):
        q, q_dot, p, J = arm.observe()
        tau = runtime.step(times[k], p, J @ q_dot, J, q, q_dot)
        p_rec[k], q_rec[k], qd_rec[k], tau_rec[k] = p, q, q_dot, tau
        arm.apply(tau)
        force[k] = arm.contact_force_n()
    p_d = runtime.reference.desired[:L, :3]
    return ExecutionLog(
        times_s=times,
        p_m=p_rec,
        p_d_m=np.array(p_d),
        q=q_rec,
        q_dot=qd_rec,
        tau_nm=tau_rec,
        contact_force_n=force,
        e_p=float(np.linalg.norm(p_d - p_rec, axis=1).sum()),
        w_end=runtime.w_nm,
    )


def _runtime(spec: Any, arm: MismatchedArm) -> CmpRuntime:
    """A runtime for ``spec``, a ``HardwareExecution`` (the client's reply): its weights and
    eq. 11's covariance are the service's, so a client that replaced a lost one goes on
    exactly where that one stood."""
    export = spec.cmp.model_dump(mode="json")
    runtime = CmpRuntime.from_export(
        export,
        tau_max_nm=arm.tau_max_nm,
        gains=RuntimeGains.from_record(spec.gains),
        w0_nm=np.asarray(spec.w),
        n_basis=spec.n_basis,
        alpha_s=spec.alpha_s,
        dt_s=spec.dt_s,
        learn=spec.learn,
    )
    # CmpRuntime takes one P_0 for every basis; eq. 11's state after some executions is one
    # P per basis, kept by the runtime as Q = 1/P. (Its constructor could take it.)
    runtime._Q[:] = 1.0 / np.asarray(spec.covariance)
    return runtime


def _post(client: CmpdbClient, job_id: int, body: dict[str, Any]) -> Any:
    for attempt in range(POST_ATTEMPTS):
        try:
            return client.post_execution(job_id, body)
        except (httpx.TransportError, ConnectionError):
            if attempt + 1 == POST_ATTEMPTS:
                raise
            time.sleep(0.5 * (attempt + 1))
    raise AssertionError("unreachable")


def run_robot_client(
    client: CmpdbClient,
    job_id: int,
    *,
    payload_kg: float = 0.0,
    friction_scale: float = 1.0,
    name: str = "stand-in",
    on_result: Callable[[Any], None] | None = None,
) -> Any:
    """Claim job ``job_id`` and run its executions on the stand-in until the job ends;
    returns the last reply, a ``HardwareLogResult`` (None if the job had ended before the
    first execution)."""
    claim = client.claim_job(job_id, client=name).claim
    arm: MismatchedArm | None = None
    last: Any = None  # the last HardwareLogResult
    while True:
        spec = client.next_execution(job_id, claim)
        if spec.done:
            return last
        if arm is None:
            robot = load_robot(spec.cmp.robot)
            arm = MismatchedArm(
                robot, robot.gains["low"], payload_kg=payload_kg, friction_scale=friction_scale
            )
        runtime = _runtime(spec, arm)  # the service holds w and P between executions
        log = run_execution(arm, runtime, np.asarray(spec.start_qpos))
        last = _post(client, job_id, log.body(claim, spec.sequence))
        if on_result is not None:
            on_result(last)
        if last.done:
            return last
