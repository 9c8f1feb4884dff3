"""Simulated execution of a CMP under low-gain impedance control (eq. 7).

``ExactEngine`` runs eq. 7 and the per-step recursive regression of eq. 10-13 for a batch of
movements at once, on ``mujoco.batch`` (or, as a cross-check, plain MuJoCo per simulation).
"""

from server.learning.sim.engine import ExactEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord

__all__ = ["ExactEngine", "ExecutionPlan", "ExecutionRecord", "ImpedancePlant"]
