"""Simulated execution of a CMP under low-gain impedance control (eq. 7), two engines.

- ``BatchedEngine``: the impedance runs inside MuJoCo (site-transmission position and
  velocity actuators, ctrl = p_d and p_dot_d), the TP feeds the motors open loop, so a whole
  iteration, or a batch of them, is one ``mujoco.rollout`` call in C. The TP is updated
  after the iteration from the recorded errors (``RecursiveRegression.update_iteration``).
- ``OnlineEngine``: the paper's per-control-step loop in Python: eq. 7 with the null-space
  projection and torque clipping, and eq. 10-11 applied at every step, so the weights
  change within an iteration.

They differ in two ways, both documented in the engines: the batched engine applies the
null-space damping K_n unprojected (as joint damping; MuJoCo has no projected actuator) and
does not clip the impedance torque, and its TP is fixed during an iteration.
"""

from server.learning.sim.batched import BatchedEngine
from server.learning.sim.online import OnlineEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord

__all__ = ["BatchedEngine", "ExecutionPlan", "ExecutionRecord", "ImpedancePlant", "OnlineEngine"]
