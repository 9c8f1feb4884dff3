"""The settings a TP is learned with: engine, eq. 13 gains and eq. 11 RLS parameters, and
each robot's defaults (``learning_params``).

Every learned CMP stores them (with the impedance gains of eq. 7), so a result can be
reproduced and generalization can refuse to mix TPs of different controllers. The engine
names live here, with the setting they validate; server/learning/sim/factory.py builds the
engine a name stands for.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from server.learning.errors import InvalidInputError
from server.learning.learning_signal import LearningGains
from server.learning.rls import DEFAULT_LAMBDA, LAMBDA, check_p0
from server.learning.robots import Robot
from server.learning.validation import finite

#: Engine names a job may ask for -> their backend of ``sim.engine.PerStepEngine``: ``exact``
#: (mujoco.batch) and ``reference`` (plain MuJoCo per simulation). Both run the same eq. 7
#: and eq. 10-13 every control step.
ENGINES = {"exact": "batch", "reference": "reference"}
DEFAULT_ENGINE = "exact"

#: Named parameter sets. ``paper``: the paper's lambda = 0.995, P_0 = 1 and
#: beta_t / alpha_t = 0.5 s, no lead, with alpha_t = r K_p (the robot's rate r, see
#: ``LEARNING_RATE``). ``default``: the same method and values except lambda = 0.999 per 1 ms
#: step (``rls.DEFAULT_LAMBDA``) and its own r.
# why: the paper's alpha_t = 1 is in units it does not give (docs/decisions/learning-rate.md)
PRESETS = ("default", "paper")
#: beta_t / alpha_t [s] of the paper (alpha_t = 1, beta_t = 0.5).
PAPER_BETA_OVER_ALPHA_S = 0.5
PAPER_P0 = 1.0


@dataclass(frozen=True)
class LearningParams:
    """``engine`` name, alpha_t [N/m] and beta_t [N s/m] of eq. 13, lambda and P_0 of eq. 11.

    ``learn_in_contact``: True (the paper) lets eq. 10 learn on every step; False (opt-in, a
    deviation) stops at an execution's first step that ends touching the scene, so the TP learns
    only the free-space part (:class:`~server.learning.sim.engine.PerStepEngine`).
    ``anti_windup``: the engine's rule at saturated motors (on in the ``default`` preset,
    off in ``paper``: eq. 10 as written). ``gain_floor`` (opt-in, a deviation; off in every
    preset): the engine's floor of one execution's eq. 10 gain at K_p / alpha_t
    (docs/decisions/execution-gain-floor.md).
    """

    engine: str
    alpha_t: float
    beta_t: float
    lam: float = LAMBDA
    p0: float = PAPER_P0
    learn_in_contact: bool = True
    anti_windup: bool = True
    gain_floor: bool = False

    def __post_init__(self) -> None:
        LearningGains(self.alpha_t, self.beta_t)  # validates both
        lam = finite("lambda", self.lam)
        if not 0.0 < lam <= 1.0:
            raise InvalidInputError("lambda", f"forgetting factor must lie in (0, 1], got {lam}")
        check_p0("p0", self.p0)

    @property
    def gains(self) -> LearningGains:
        return LearningGains(self.alpha_t, self.beta_t)

    def to_record(self) -> dict[str, Any]:
        """Flat record: ``learning_alpha_t``, ..., ``learning_lambda``, and ``engine``; with
        ``learning_in_contact`` 0 when the TP learned in free space only and
        ``learning_anti_windup`` 1 when the engine's anti-windup was on, ``learning_gain_floor`` 1
        when its gain floor was (records hold numbers, and one without the keys learned as the
        paper does)."""
        values = asdict(self)
        engine = values.pop("engine")
        values["lambda"] = values.pop("lam")
        if not values.pop("learn_in_contact"):
            values["in_contact"] = 0.0
        if values.pop("anti_windup"):
            values["anti_windup"] = 1.0
        if values.pop("gain_floor"):
            values["gain_floor"] = 1.0
        return {**{f"learning_{k}": v for k, v in values.items()}, "engine": engine}


#: alpha_t / K_p per robot and preset; beta_t / alpha_t = 0.5 s throughout.
# why: chosen on the 20 movements of the learning matrix, never on one experiment
# (docs/decisions/learning-rate.md)
LEARNING_RATE = {
    "default": {"coman_arm": 0.6, "iiwa14": 0.7},
    "paper": {"coman_arm": 0.3, "iiwa14": 0.5},
}
DEFAULT_LEARNING_RATE = 0.5
LAMBDA_BY_PRESET = {"default": DEFAULT_LAMBDA, "paper": LAMBDA}
#: The engine's anti-windup: on by default (it acts only at a saturated motor), off in the
#: paper's preset, which runs eq. 10 as written.
ANTI_WINDUP_BY_PRESET = {"default": True, "paper": False}


def learning_params(
    robot: Robot,
    *,
    preset: str = "default",
    engine: str | None = None,
    alpha_t: float | None = None,
    beta_t: float | None = None,
    lam: float | None = None,
    p0: float | None = None,
    learn_in_contact: bool | None = None,
    anti_windup: bool | None = None,
    gain_floor: bool | None = None,
) -> LearningParams:
    """The robot's learning settings from ``preset``, with any value given overriding it.

    alpha_t = r K_p of the low preset (r: the robot's own, a registered arm's by
    ``robots.gain_rule``, else from LEARNING_RATE), beta_t = 0.5 s x alpha_t,
    P_0 = 1; lambda 0.999 (``default``) or the paper's 0.995 (``paper``). ``beta_t``
    follows an overridden alpha_t.
    """
    if preset not in PRESETS:
        raise InvalidInputError("preset", f"must be one of {PRESETS}, got {preset!r}")
    engine = engine or DEFAULT_ENGINE
    if engine not in ENGINES:
        raise InvalidInputError("engine", f"must be one of {tuple(ENGINES)}, got {engine!r}")
    rate = robot.learning_rate.get(preset) or LEARNING_RATE[preset].get(
        robot.arm or robot.name, DEFAULT_LEARNING_RATE
    )
    alpha = rate * robot.gains["low"].kp_n_per_m if alpha_t is None else alpha_t
    return LearningParams(
        engine=engine,
        alpha_t=alpha,
        beta_t=PAPER_BETA_OVER_ALPHA_S * alpha if beta_t is None else beta_t,
        lam=LAMBDA_BY_PRESET[preset] if lam is None else lam,
        p0=PAPER_P0 if p0 is None else p0,
        learn_in_contact=True if learn_in_contact is None else learn_in_contact,
        anti_windup=ANTI_WINDUP_BY_PRESET[preset] if anti_windup is None else anti_windup,
        gain_floor=bool(gain_floor),  # opt-in: no preset turns it on
    )


def learning_gains(robot: Robot) -> LearningGains:
    """The robot's default eq. 13 gains (``learning_params(robot).gains``)."""
    return learning_params(robot).gains


def execution_gain_floor(kp_n_per_m: float, params: LearningParams) -> float:
    """The floor of one execution's eq. 10 gain per basis, K_p / alpha_t (0: off, or no
    learning); the engine's ``PerStepEngine.min_execution_gain``."""
    if not params.gain_floor or params.alpha_t <= 0.0:
        return 0.0
    return float(kp_n_per_m / params.alpha_t)
