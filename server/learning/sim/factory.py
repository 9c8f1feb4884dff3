"""The engine a name stands for: :func:`make_engine` builds a :class:`PerStepEngine` on a
robot from an engine name of ``params.ENGINES`` (``exact`` / ``reference``)."""

from __future__ import annotations

from server.learning.errors import InvalidInputError
from server.learning.learning_signal import LearningGains
from server.learning.params import DEFAULT_ENGINE, ENGINES, learning_gains
from server.learning.robots import ImpedanceGains, Robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plant import ImpedancePlant


def make_engine(
    robot: Robot,
    engine: str = DEFAULT_ENGINE,
    *,
    gains: ImpedanceGains | None = None,
    learning: LearningGains | None = None,
    payload_kg: float = 0.0,
    nthread: int = 1,
    learn_in_contact: bool = True,
    anti_windup: bool = True,
    gain_floor: bool = False,
) -> PerStepEngine:
    """The engine ``engine`` on the robot with ``gains`` (default: its low preset);
    ``learn_in_contact`` False: the opt-in of :class:`PerStepEngine`; ``anti_windup``: its
    rule at saturated motors (False: eq. 10 as written); ``gain_floor``: its floor of one
    execution's eq. 10 gain (False: eq. 10-11 as written)."""
    if engine not in ENGINES:
        raise InvalidInputError("engine", f"must be one of {tuple(ENGINES)}, got {engine!r}")
    plant = ImpedancePlant(robot, gains or robot.gains["low"], payload_kg)
    return PerStepEngine(
        plant,
        learning or learning_gains(robot),
        nthread=nthread,
        backend=ENGINES[engine],
        learn_in_contact=learn_in_contact,
        anti_windup=anti_windup,
        gain_floor=gain_floor,
    )
