"""Simulated execution of a CMP under low-gain impedance control (eq. 7).

``PerStepEngine`` runs eq. 7 and the per-step recursive regression of eq. 10-13 for a batch
of movements at once, on ``mujoco.batch`` (the ``exact`` engine) or, as a cross-check, plain
MuJoCo per simulation (the ``reference`` engine); ``factory.make_engine`` builds either.
"""

from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord

__all__ = ["ExecutionPlan", "ExecutionRecord", "ImpedancePlant", "PerStepEngine"]
