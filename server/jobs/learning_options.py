"""A learn or expand job's learning options, read from its stored params as one typed object.

POST /jobs stores the options a request gives (``server.api.schemas.jobs.LearningOptions``,
dumped by alias without the unset ones) in the job's params; the job function reads them
back here, in one place, instead of key by key. The jobs layer does not import the API: the
two share LEARNING_OPTION_KEYS, and tests/jobs/test_learning_options.py holds them alike.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from server.learning.learner import LearningConfig
from server.learning.params import LearningParams, learning_params
from server.learning.robots import Robot

#: A job's e_c when it sets none: 1 mm mean error per step (eq. 14: e_c = L x 1 mm).
DEFAULT_MEAN_ERROR_M = 1e-3
DEFAULT_MAX_ITERATIONS = 15
DEFAULT_PRESET = "default"


def _number(kind: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda value: None if value is None else kind(value)


def _as_stored(value: Any) -> Any:
    return value


#: Each params key of the options, in the schema's order: the dataclass field that holds it
#: and how its JSON value is read (the schema validated it before it was stored).
_READ: dict[str, tuple[str, Callable[[Any], Any]]] = {
    "e_c": ("e_c", _number(float)),
    "max_iterations": ("max_iterations", _number(int)),
    "engine": ("engine", _as_stored),
    "preset": ("preset", _as_stored),
    "alpha_t": ("alpha_t", _number(float)),
    "beta_t": ("beta_t", _number(float)),
    "lambda": ("lam", _number(float)),  # "lambda" is a Python keyword
    "p0": ("p0", _number(float)),
    "learn_in_contact": ("learn_in_contact", _as_stored),
    "anti_windup": ("anti_windup", _as_stored),
    "gain_floor": ("gain_floor", _as_stored),
}
#: The keys of a job's params that hold its learning options, as POST /jobs names them.
LEARNING_OPTION_KEYS = tuple(_READ)


@dataclass(frozen=True)
class JobLearningOptions:
    """The options as the request gave them: None where it gave none (the preset's value, or
    the defaults above, apply).

    ``e_c``: the e_p threshold of eq. 14 [m]; ``alpha_t`` [N/m] and ``beta_t`` [N s/m] of
    eq. 13; ``lam`` and ``p0``: lambda and P_0 of eq. 11; ``engine``, ``preset`` and
    ``learn_in_contact``, ``anti_windup`` and ``gain_floor`` as in POST /jobs.
    """

    e_c: float | None = None
    max_iterations: int | None = None
    engine: str | None = None
    preset: str | None = None
    alpha_t: float | None = None
    beta_t: float | None = None
    lam: float | None = None
    p0: float | None = None
    learn_in_contact: bool | None = None
    anti_windup: bool | None = None
    gain_floor: bool | None = None

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> JobLearningOptions:
        """The options among a job's ``params`` (its other keys are not options)."""
        return cls(**{name: read(params.get(key)) for key, (name, read) in _READ.items()})

    def learning_params(self, robot: Robot) -> LearningParams:
        """The job's learning settings: its preset (default ``default``) and any value it
        sets; InvalidInputError (the core's rules) names the bad one."""
        return learning_params(
            robot,
            preset=self.preset or DEFAULT_PRESET,
            engine=self.engine,
            alpha_t=self.alpha_t,
            beta_t=self.beta_t,
            lam=self.lam,
            p0=self.p0,
            learn_in_contact=self.learn_in_contact,
            anti_windup=self.anti_windup,
            gain_floor=self.gain_floor,
        )

    def learning_config(
        self, n_steps: int, learning: LearningParams, done: int = 0
    ) -> LearningConfig:
        """The stopping rule for a movement of ``n_steps`` control steps, with eq. 11's lambda
        and P_0 of ``learning``. ``done``: executions a resumed job already made; they count
        against max_iterations."""
        mean_m = DEFAULT_MEAN_ERROR_M if self.e_c is None else self.e_c / n_steps
        limit = self.max_iterations or DEFAULT_MAX_ITERATIONS
        return LearningConfig(
            mean_error_m=mean_m,
            max_iterations=max(1, limit - done),
            lam=learning.lam,
            p0=learning.p0,
        )
