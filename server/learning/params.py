"""The settings a TP is learned with: engine, eq. 13 gains and eq. 11 RLS parameters.

Every learned CMP stores them (with the impedance gains of eq. 7), so a result can be
reproduced and generalization can refuse to mix TPs of different controllers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from server.learning.controller import LearningGains
from server.learning.errors import InvalidInputError
from server.learning.rls import LAMBDA
from server.learning.validation import finite

#: Named parameter sets. ``paper``: the paper's lambda = 0.995, P_0 = 1 and
#: beta_t / alpha_t = 0.5 s, no lead; its alpha_t = 1 is in the units of CoMan's controller,
#: which the paper does not give, so alpha_t is scaled to the impedance: alpha_t = r K_p with
#: the robot's rate r (see ``protocols.setup.LEARNING_RATE``). ``default``: the same method
#: and values except lambda = 0.999 per 1 ms step (``protocols.setup.DEFAULT_LAMBDA`` says
#: why) and its own r.
PRESETS = ("default", "paper")
#: beta_t / alpha_t [s] of the paper (alpha_t = 1, beta_t = 0.5).
PAPER_BETA_OVER_ALPHA_S = 0.5
PAPER_P0 = 1.0


@dataclass(frozen=True)
class LearningParams:
    """``engine`` name, alpha_t [N/m] and beta_t [N s/m] of eq. 13, lambda and P_0 of eq. 11.

    ``learn_in_contact``: True (the paper) lets eq. 10 learn on every step; False (opt-in, a
    deviation) stops at an execution's first step that ends touching the scene, so the TP learns
    only the free-space part (:class:`~server.learning.sim.engine.ExactEngine`).
    """

    engine: str
    alpha_t: float
    beta_t: float
    lam: float = LAMBDA
    p0: float = PAPER_P0
    learn_in_contact: bool = True

    def __post_init__(self) -> None:
        LearningGains(self.alpha_t, self.beta_t)  # validates both
        lam = finite("lambda", self.lam)
        if not 0.0 < lam <= 1.0:
            raise InvalidInputError("lambda", f"forgetting factor must lie in (0, 1], got {lam}")
        p0 = finite("p0", self.p0)
        if p0 <= 0.0:
            raise InvalidInputError("p0", f"must be > 0, got {p0}")

    @property
    def gains(self) -> LearningGains:
        return LearningGains(self.alpha_t, self.beta_t)

    def to_record(self) -> dict[str, Any]:
        """Flat record: ``learning_alpha_t``, ..., ``learning_lambda``, and ``engine``; with
        ``learning_in_contact`` 0 when the TP learned in free space only (records hold numbers,
        and one without the key learned as the paper does)."""
        values = asdict(self)
        engine = values.pop("engine")
        values["lambda"] = values.pop("lam")
        if not values.pop("learn_in_contact"):
            values["in_contact"] = 0.0
        return {**{f"learning_{k}": v for k, v in values.items()}, "engine": engine}
