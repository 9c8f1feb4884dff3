"""A recorder of what the per-step engine reads and commands at each control step.

Off by default (``PerStepEngine(step_log=None)``): with a log, the engine's stepper is
wrapped once, so the loop itself runs the same code either way. A robot-side controller is
checked against the engine with it (tests/runtime): the same inputs must give the same
torques and weights.
"""

from __future__ import annotations

import numpy as np

from server.learning.sim.steppers import Observation, Stepper
from server.learning.validation import FloatArray


class StepLog:
    """Per step k, Shape (B, ...) each: ``q`` [rad], ``q_dot`` [rad/s], ``p`` [m] and ``J``
    [m/rad] as the engine observed them, and ``tau`` [N m] the command it applied (eq. 7,
    before the motors' clamp). ``stack(name)`` gives Shape (L, B, ...)."""

    def __init__(self) -> None:
        self.q: list[FloatArray] = []
        self.q_dot: list[FloatArray] = []
        self.p: list[FloatArray] = []
        self.J: list[FloatArray] = []
        self.tau: list[FloatArray] = []

    def stack(self, name: str) -> FloatArray:
        return np.stack(getattr(self, name))

    def runtime_inputs(self, b: int = 0) -> list[tuple[FloatArray, ...]]:
        """Simulation ``b``'s steps as a robot-side controller takes them (``CmpRuntime.step``
        after t): (p, p_dot, J, q, q_dot) per logged step, p_dot = J q_dot as the engine forms
        it. Every execution the log holds, one after another."""
        q, q_dot, p, J = (self.stack(name)[:, b] for name in ("q", "q_dot", "p", "J"))
        return [(p[k], J[k] @ q_dot[k], J[k], q[k], q_dot[k]) for k in range(len(q))]


class RecordingStepper:
    """``inner`` with every observation and command copied into ``log``."""

    def __init__(self, inner: Stepper, log: StepLog) -> None:
        self.inner = inner
        self.log = log

    def reset(self, q0_rad: FloatArray) -> None:
        self.inner.reset(q0_rad)

    def observe(self) -> Observation:
        q, q_dot, p, J = self.inner.observe()
        for name, value in (("q", q), ("q_dot", q_dot), ("p", p), ("J", J)):
            getattr(self.log, name).append(np.array(value))  # the batch reuses its buffers
        return q, q_dot, p, J

    def apply(self, tau_nm: FloatArray) -> None:
        self.log.tau.append(np.array(tau_nm))
        self.inner.apply(tau_nm)

    def failed(self) -> np.ndarray:
        return self.inner.failed()

    def contact_force_n(self) -> FloatArray:
        return self.inner.contact_force_n()
