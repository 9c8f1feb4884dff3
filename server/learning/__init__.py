"""The pure CMP core: DMPs, torque primitives, their learning and generalization.

No HTTP, SQL, viewer or other I/O lives here; runners adapt it. Glossary (Petrič et al.):

==============  ==========================================================  =========
symbol          meaning                                                     equation
==============  ==========================================================  =========
h(t)            CMP: desired motion p_d(t) and feedforward torque tau_f(t)  (1)
y, z, g, tau    DMP position, scaled velocity, goal, temporal scaling [s]   (2), (3)
x, h, alpha_x   DMP phase, slow-down feedback, phase decay rate             (4)
f, w, psi       forcing term, its weights, radial basis functions           (5), (6)
tau_u           commanded joint torque of the impedance controller          (7)
K_p, K_d, K_n   Cartesian stiffness, damping; null-space damping            (7)
tau_f, s        torque primitive and its time-driven phase                  (8), (9)
w_ij, P_ij      TP weight and RLS covariance of basis i, joint j            (10), (11)
lambda          RLS forgetting factor (0.995)                               (11)
eps, alpha_t,   learning signal J^T(alpha_t e + beta_t e_dot) and its       (13)
beta_t          gains
e_p, e_c        summed tracking error of an iteration and its threshold     (14)
c               query of a CMP in the database                              (15), (16)
P_0, r          initial RLS covariance; GPR variance ratio that scales a    (11), (16)
                warm start's P_0 (ours, warm_start.py)
==============  ==========================================================  =========

The file of each equation (under server/learning/):

==========  =================================================================================
equation    file
==========  =================================================================================
(1)         cmp.py (``Cmp``)
(2)-(6)     dmp.py (``Dmp``); the phase of (4) in phase.py, the bases of (5), (6) in basis.py
(7)         impedance.py (``ImpedanceLaw``)
(8), (9)    tp.py (``TorquePrimitive``); the phase of (9) in phase.py (``TorquePhase``)
(10), (11)  rls.py (``RecursiveRegression``, ``IterationSchedule``)
(13)        learning_signal.py (``learning_signal``, ``LearningGains``)
(14)        error_metric.py (``e_p_m``, ``e_c_m``); learner.py stops on it, when to check in
            check_rule.py (``should_check``)
(15), (16)  gpr/model.py (``GprModel``); a warm start's P_0 from it in warm_start.py
==========  =================================================================================

Every control step runs (7) and (10)-(13): sim/engine.py (``PerStepEngine``).
"""

from server.learning.basis import RbfBasis
from server.learning.cmp import Cmp
from server.learning.dmp import Dmp, DmpTrajectory
from server.learning.errors import (
    CmpError,
    DivergenceError,
    InvalidInputError,
    ModelUnavailableError,
)
from server.learning.phase import DmpPhase, TorquePhase
from server.learning.rls import IterationSchedule, RecursiveRegression
from server.learning.tp import TorquePrimitive

__all__ = [
    "Cmp",
    "CmpError",
    "DivergenceError",
    "Dmp",
    "DmpPhase",
    "DmpTrajectory",
    "InvalidInputError",
    "IterationSchedule",
    "ModelUnavailableError",
    "RbfBasis",
    "RecursiveRegression",
    "TorquePhase",
    "TorquePrimitive",
]
