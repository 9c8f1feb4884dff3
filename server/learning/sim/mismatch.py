"""A robot's MuJoCo arm with a mismatch its controller and the service do not know: a
hardware stand-in (issue 24, ``cmpdb robot-client``).

The mismatch is what a real arm adds to its model: an unknown payload at the hand
(``payload_kg`` [kg], a point mass at the end-effector site, as ``ImpedancePlant`` adds it)
and joint friction other than the model's (``friction_scale``: the Coulomb ``frictionloss``
and the viscous ``damping`` of every joint times F). The controller (``cmpdb.runtime``) sees
only t, p, p_dot, J, q and q_dot of the steps, as on a real robot.
"""

from __future__ import annotations

import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.robots import ImpedanceGains, Robot
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.steppers import LoopStepper
from server.learning.validation import FloatArray, finite


class MismatchedArm:
    """One simulated arm: ``reset`` at a posture, then ``observe`` / ``apply`` per step.

    ``gains`` only lay out the model's motors (the physics is the same for any gains)."""

    def __init__(
        self,
        robot: Robot,
        gains: ImpedanceGains,
        *,
        payload_kg: float = 0.0,
        friction_scale: float = 1.0,
    ) -> None:
        scale = finite("friction_scale", friction_scale)
        if scale < 0.0:
            raise InvalidInputError("friction_scale", f"must be >= 0, got {friction_scale}")
        self.plant = ImpedancePlant(robot, gains, payload_kg)
        model = self.plant.model  # mutable: the scaled friction is this arm's alone
        model.dof_frictionloss[:] = model.dof_frictionloss * scale
        model.dof_damping[:] = model.dof_damping * scale
        self.payload_kg = float(payload_kg)
        self.friction_scale = scale
        self._stepper = LoopStepper(self.plant, 1)

    @property
    def timestep_s(self) -> float:
        return self.plant.timestep_s

    @property
    def tau_max_nm(self) -> FloatArray:
        """The motors' limits, Shape (M,) [N m]; MuJoCo clamps ctrl to them."""
        return np.asarray(self.plant.law.tau_max_nm)

    def reset(self, q0_rad: FloatArray) -> None:
        """At rest at the posture ``q0_rad`` Shape (nq,) [rad]."""
        self._stepper.reset(np.asarray(q0_rad, dtype=np.float64)[None, :])

    def observe(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(q Shape (M,) [rad], q_dot Shape (M,) [rad/s], p Shape (3,) [m], J Shape (3, M)),
        base frame (the engine's robots have it at the world origin). Copies."""
        q, q_dot, p, J = self._stepper.observe()
        return q[0].copy(), q_dot[0].copy(), p[0].copy(), J[0].copy()

    def apply(self, tau_nm: FloatArray) -> None:
        """One MuJoCo step with the command ``tau_nm`` Shape (M,) [N m]."""
        self._stepper.apply(np.asarray(tau_nm, dtype=np.float64)[None, :])

    def contact_force_n(self) -> float:
        """The net contact force with the scene after the last step [N]."""
        return float(self._stepper.contact_force_n()[0])

    def failed(self) -> bool:
        """Whether MuJoCo found the simulation unstable since the reset."""
        return bool(self._stepper.failed()[0])
