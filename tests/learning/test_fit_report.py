"""FitReport.from_dict: a stored or imported report read back exactly, or refused naming
the key (an import's ``fit``)."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning import InvalidInputError
from server.learning.demonstration import Demonstration, FitReport, fit_dmp
from tests.utils import min_jerk


def _report(smoothing) -> FitReport:
    rng = np.random.default_rng(3)
    demos = []
    for duration_s in (1.0, 1.3):
        t = np.linspace(0.0, duration_s, 200)
        y = min_jerk(t, duration_s, np.zeros(3), np.array([0.1, 0.0, 0.0]))
        demos.append(Demonstration.of(t, y + rng.normal(0.0, 2e-4, y.shape)))
    return fit_dmp(demos, n_basis=15, smoothing=smoothing)[1]


@pytest.mark.parametrize("smoothing", ["auto", 0.05])
def test_a_report_reads_back_exactly(smoothing) -> None:
    report = _report(smoothing)
    assert FitReport.from_dict(report.to_dict()) == report
    assert FitReport.from_dict(report.to_dict()).to_dict() == report.to_dict()


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"spread_max_m": [0.1]}, "fit.spread_max_m"),  # one value for two demonstrations
        ({"noise_rms_m": -1e-3}, "fit.noise_rms_m"),
        ({"residual_rms_m": float("nan")}, "fit.residual_rms_m"),
        ({"n_samples": 0}, "fit.n_samples"),
        ({"n_demonstrations": 40}, "fit.n_demonstrations"),
        ({"smoothing": "gaussian"}, "fit.smoothing"),
        ({"durations_s": [1.0, 1e9]}, "fit.durations_s"),
    ],
)
def test_a_bad_report_names_its_key(change, field: str) -> None:
    with pytest.raises(InvalidInputError) as info:
        FitReport.from_dict({**_report("auto").to_dict(), **change})
    assert info.value.field == field
    document = _report("auto").to_dict()
    del document["spread_mean_m"]
    with pytest.raises(InvalidInputError) as info:
        FitReport.from_dict(document)
    assert (info.value.field, info.value.message) == ("fit.spread_mean_m", "missing")
