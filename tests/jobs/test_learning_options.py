"""The learning options of learn and expand jobs: one schema (POST /jobs) and one typed
reader of the stored params (the job function), with the same names."""

from __future__ import annotations

import json
from dataclasses import astuple, fields
from typing import Any

import pytest
from pydantic import BaseModel

from server.api.schemas.jobs import ExpandJobCreate, LearningOptions, LearnJobCreate
from server.jobs.execute import job_learning_params
from server.jobs.learning_options import (
    DEFAULT_MAX_ITERATIONS,
    DEFAULT_MEAN_ERROR_M,
    LEARNING_OPTION_KEYS,
    JobLearningOptions,
)
from server.learning.params import LearningParams
from server.learning.robots import load_robot

#: Every option, each with a value of its own and none its default.
OPTIONS: dict[str, Any] = {
    "e_c": 0.25,
    "max_iterations": 7,
    "engine": "reference",
    "preset": "paper",
    "alpha_t": 1200.0,
    "beta_t": 600.0,
    "lambda": 0.99,
    "p0": 2.0,
    "learn_in_contact": False,
    "anti_windup": True,  # the paper preset's is False: the option overrides it
    "gain_floor": True,  # opt-in: no preset turns it on
}
JOBS = [
    (LearnJobCreate, {"type": "learn", "cmp_id": 1, "init": "zero"}),
    (ExpandJobCreate, {"type": "expand", "robot": "coman_arm", "queries": [[0.1, 0.0]]}),
]


def _names(model: type[BaseModel]) -> tuple[str, ...]:
    """The body's keys of ``model``'s fields (``lambda``, not ``lambda_``)."""
    return tuple(field.alias or name for name, field in model.model_fields.items())


def test_the_schema_and_the_reader_name_the_same_options() -> None:
    assert _names(LearningOptions) == LEARNING_OPTION_KEYS
    assert len(fields(JobLearningOptions)) == len(LEARNING_OPTION_KEYS)
    assert set(OPTIONS) == set(LEARNING_OPTION_KEYS)  # the tests below set every one


@pytest.mark.parametrize(("model", "own"), JOBS)
def test_learn_and_expand_jobs_take_the_options_after_their_own_fields(
    model: type[BaseModel], own: dict[str, Any]
) -> None:
    assert issubclass(model, LearningOptions)
    assert _names(model)[-len(LEARNING_OPTION_KEYS) :] == LEARNING_OPTION_KEYS
    assert set(own) <= set(_names(model)[: -len(LEARNING_OPTION_KEYS)])


@pytest.mark.parametrize(("model", "own"), JOBS)
def test_stored_options_read_back_as_the_request_gave_them(
    model: type[BaseModel], own: dict[str, Any]
) -> None:
    body = model.model_validate({**own, **OPTIONS})
    # as POST /jobs stores them: dumped by alias, through JSON, with the robot added
    params = json.loads(json.dumps(body.model_dump(exclude_none=True, by_alias=True)))
    options = JobLearningOptions.from_params({**params, "robot": "coman_arm"})
    assert astuple(options) == tuple(OPTIONS[key] for key in LEARNING_OPTION_KEYS)
    unset = model.model_validate(own).model_dump(exclude_none=True, by_alias=True)
    assert JobLearningOptions.from_params(unset) == JobLearningOptions()


def test_the_job_learns_with_the_options_it_was_given() -> None:
    options = JobLearningOptions.from_params(OPTIONS)
    learning = job_learning_params(load_robot("coman_arm"), options)
    assert learning == LearningParams(
        engine="reference",
        alpha_t=1200.0,
        beta_t=600.0,
        lam=0.99,
        p0=2.0,
        learn_in_contact=False,
        anti_windup=True,
        gain_floor=True,
    )
    n_steps = 500
    config = options.learning_config(n_steps, learning, done=2)
    assert config.mean_error_m == pytest.approx(0.25 / n_steps, rel=1e-12)  # e_c = L x mean
    assert (config.max_iterations, config.lam, config.p0) == (7 - 2, 0.99, 2.0)


def test_options_left_out_take_the_defaults() -> None:
    learning = job_learning_params(load_robot("coman_arm"), JobLearningOptions())
    assert learning.engine == "exact" and learning.learn_in_contact and learning.anti_windup
    assert not learning.gain_floor  # the opt-in: eq. 10-11 as written unless asked
    config = JobLearningOptions().learning_config(500, learning, done=DEFAULT_MAX_ITERATIONS)
    assert config.mean_error_m == DEFAULT_MEAN_ERROR_M
    assert config.max_iterations == 1  # a resumed job that used them all still runs one
