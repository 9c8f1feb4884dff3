"""What one execution tracks: the DMP's desired motion and the TP's basis, per sim step."""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

from server.learning.basis import RbfBasis
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.phase import TorquePhase
from server.learning.rls import IterationSchedule
from server.learning.robots import Robot
from server.learning.tp import ALPHA_S, TorquePrimitive
from server.learning.validation import FloatArray, finite_array, positive
from server.learning.workspace import start_posture

#: ``ExecutionPlan.schedule``'s, kept per TP basis, duration, time grid and lambda: the queries
#: of an expand job share one (a 1,000-step schedule is a 4 ms Python loop). The oldest goes
#: past SCHEDULES_KEPT (3,000 steps x 30 bases is 2.9 MB).
SCHEDULES_KEPT = 8
_schedules: dict[tuple[object, ...], IterationSchedule] = {}
_schedules_lock = threading.Lock()


def plan_steps(tau_s: float, dt_s: float) -> int:
    """L of eq. 14: the control steps of an execution of a movement of ``tau_s`` [s] at the
    simulator's step ``dt_s`` [s] (what ``ExecutionPlan`` samples)."""
    return max(2, math.ceil(tau_s / dt_s - 1e-9))


@dataclass(frozen=True, eq=False)
class ExecutionPlan:
    """The DMP sampled at the simulator's step ``dt_s`` over its duration tau.

    ``p_d_m``, ``p_dot_d_m_s``, ``p_ddot_d_m_s2`` Shape (L, 3), base frame; step k is time
    k dt. The demonstration's own sampling never enters: the DMP is integrated at ``dt_s``.
    ``n_basis`` and ``alpha_s`` fix the TP basis (eq. 8-9) over the same L steps.
    ``q0_rad`` Shape (nq,): the posture every execution starts from, at rest (the IK
    posture of the DMP's y0, ``server.learning.workspace.start_posture``), and the reference
    of eq. 7's null-space posture spring; None: the robot's home keyframe.
    """

    dmp: Dmp
    dt_s: float
    n_basis: int = 30
    alpha_s: float = ALPHA_S
    q0_rad: FloatArray | None = None
    times_s: FloatArray = field(init=False, repr=False)
    p_d_m: FloatArray = field(init=False, repr=False)
    p_dot_d_m_s: FloatArray = field(init=False, repr=False)
    p_ddot_d_m_s2: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        dt = positive("dt", self.dt_s)
        if self.dmp.n_dof != 3:
            raise InvalidInputError(
                "dmp.w", f"a Cartesian position DMP has 3 DOF, not {self.dmp.n_dof}"
            )
        if self.q0_rad is not None:
            object.__setattr__(self, "q0_rad", finite_array("q0_rad", self.q0_rad, (None,)))
        n_steps = plan_steps(self.dmp.tau_s, dt)
        traj = self.dmp.rollout(dt, duration_s=n_steps * dt)
        object.__setattr__(self, "times_s", traj.times_s[:n_steps])
        object.__setattr__(self, "p_d_m", traj.p_d[:n_steps])
        object.__setattr__(self, "p_dot_d_m_s", traj.p_dot_d[:n_steps])
        object.__setattr__(self, "p_ddot_d_m_s2", traj.p_ddot_d[:n_steps])

    @property
    def n_steps(self) -> int:
        """L of eq. 14."""
        return int(self.times_s.size)

    @property
    def tau_s(self) -> float:
        return self.dmp.tau_s

    def start_qpos(self, robot: Robot) -> FloatArray:
        """The posture its executions start from on ``robot``. Shape (nq,) [rad]."""
        return robot.home_qpos if self.q0_rad is None else self.q0_rad

    @cached_property
    def basis(self) -> RbfBasis:
        return RbfBasis(self.n_basis, self.alpha_s)

    @cached_property
    def s(self) -> FloatArray:
        """TP phase per step (eq. 9). Shape (L,)."""
        return TorquePhase(self.alpha_s).s_of_time(self.times_s, self.tau_s)

    @cached_property
    def psi(self) -> FloatArray:
        """Raw activations per step. Shape (L, N)."""
        return self.basis.psi(self.s)

    @cached_property
    def psi_normalized(self) -> FloatArray:
        return self.basis.normalized(self.s)

    def schedule(self, lam: float) -> IterationSchedule:
        """The covariance path of eq. 11 over this plan for forgetting factor ``lam``: the one
        of every plan with the same TP basis and time grid (it depends on psi only)."""
        key = (self.n_basis, self.alpha_s, self.tau_s, self.times_s.tobytes(), float(lam))
        with _schedules_lock:
            kept = _schedules.get(key)
        if kept is None:
            kept = IterationSchedule(self.psi, lam)
            with _schedules_lock:
                while len(_schedules) >= SCHEDULES_KEPT:
                    del _schedules[next(iter(_schedules))]
                kept = _schedules.setdefault(key, kept)
        return kept

    def zero_tp(self, n_joints: int) -> TorquePrimitive:
        return TorquePrimitive.zeros(n_joints, self.n_basis, self.tau_s, self.alpha_s)

    def retime(self, tp: TorquePrimitive) -> TorquePrimitive:
        """``tp``'s weights tied to this plan's duration tau and phase constant (eq. 8-9).

        The weights live on the phase s, not on time: a TP that GPR predicted (its tau is
        regressed too, eq. 16) or that was stored for another duration is the same primitive
        stretched to this plan. A start, not the answer: the learner corrects it.
        """
        retimed = TorquePrimitive(w=tp.w, tau_s=self.tau_s, alpha_s=self.alpha_s)
        self.check_tp(retimed)
        return retimed

    def check_tp(self, tp: TorquePrimitive) -> None:
        if tp.n_basis != self.n_basis or not math.isclose(tp.tau_s, self.tau_s):
            raise InvalidInputError(
                "tp",
                f"TP has N={tp.n_basis}, tau={tp.tau_s} s; the plan needs N={self.n_basis}, "
                f"tau={self.tau_s} s (a TP is tied to its execution time)",
            )

    def feedforward_nm(self, tp: TorquePrimitive) -> FloatArray:
        """tau_f(s(t_k)) per step (eq. 8). Shape (L, M)."""
        return self.psi_normalized @ tp.w.T


def plans_for(
    robot: Robot, dmps: Sequence[Dmp], n_basis: int = 30, *, from_start: bool = False
) -> list[ExecutionPlan]:
    """One plan per DMP at the robot's timestep, with ``n_basis`` TP bases, starting at home;
    ``from_start``: at the IK posture of each DMP's y0 (``workspace.start_posture``; an
    unreachable start raises InvalidInputError naming ``dmps.i``)."""
    plans = []
    for i, dmp in enumerate(dmps):
        q0 = start_posture(robot, dmp.y0).require(f"dmps.{i}") if from_start else None
        plans.append(ExecutionPlan(dmp, robot.timestep_s, n_basis=n_basis, q0_rad=q0))
    return plans
