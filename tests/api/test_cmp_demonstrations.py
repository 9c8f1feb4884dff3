"""POST /cmps with several demonstrations (issue 22): one DMP fitted to all, its fit report
stored and returned (and exported), the old single ``demonstration`` kept, and every bad
body refused with a 422 naming the field (the demonstration's index), nothing stored."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from server.api.schemas.cmps import MAX_TOTAL_SAMPLES
from server.learning.demonstration import MAX_DEMONSTRATIONS
from tests.utils import cmp_create_body, demonstration_body, table_snapshot

CMPS = "/api/v1/cmps"
HOME_M = (0.1596, -0.1387, -0.2062)  # coman_arm's home end effector, as demonstration_body


def _body(demonstrations: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    body = cmp_create_body(**extra)
    del body["demonstration"]
    return {**body, "demonstrations": demonstrations}


def _noisy(seed: int, *, noise_m: float, rate_hz: float = 250.0, duration_s: float = 2.0):
    """A min-jerk reach of 10 cm from home sampled at ``rate_hz`` with Gaussian noise."""
    demo = demonstration_body(n_samples=int(duration_s * rate_hz) + 1, duration_s=duration_s)
    rng = np.random.default_rng(seed)
    positions = np.array(demo["positions"]) + rng.normal(0.0, noise_m, (len(demo["times"]), 3))
    return {"times": demo["times"], "positions": positions.tolist()}


def _refused(api: TestClient, database: Database, body: dict[str, Any]) -> tuple[str, str]:
    before = table_snapshot(database.engine)
    response = api.post(CMPS, json=body)
    assert response.status_code == 422, response.text
    assert table_snapshot(database.engine) == before  # nothing stored
    (error,) = response.json()["errors"]
    return error["field"], error["detail"]


def test_one_demonstration_reports_its_fit(api: TestClient) -> None:
    response = api.post(CMPS, json=_body([_noisy(1, noise_m=5e-4)], n_basis=30))
    assert response.status_code == 201, response.text
    fit = response.json()["fit"]
    assert (fit["smoothing"], fit["n_demonstrations"], fit["n_samples"]) == ("auto", 1, 501)
    # The noise the fit assumed is the noise added: 0.5 mm rms per axis, within 10 %.
    assert abs(fit["noise_rms_m"] - 5e-4) < 5e-5
    assert fit["durations_s"] == [2.0]
    assert len(fit["spread_mean_m"]) == len(fit["spread_max_m"]) == 1
    # The same report on a read, and in the export.
    cmp_id = response.json()["id"]
    assert api.get(f"{CMPS}/{cmp_id}").json()["fit"] == fit
    assert api.get(f"{CMPS}/{cmp_id}/export").json()["fit"] == fit


def test_several_demonstrations_report_their_spread(api: TestClient) -> None:
    base = demonstration_body(n_samples=301, duration_s=1.5)
    # The second recording: 20 % slower and 1 cm higher in z all the way.
    shifted = demonstration_body(n_samples=361, duration_s=1.8, start_m=(0.1596, -0.1387, -0.1962))
    response = api.post(CMPS, json=_body([base, shifted], n_basis=30))
    assert response.status_code == 201, response.text
    fit = response.json()["fit"]
    assert fit["n_demonstrations"] == 2 and fit["n_samples"] == 301 + 361
    assert fit["durations_s"] == pytest.approx([1.5, 1.8], abs=1e-12)
    # One DMP between the two: each lies about 5 mm (half the 1 cm) from it.
    assert fit["spread_mean_m"] == pytest.approx([5e-3, 5e-3], abs=5e-4)
    assert max(fit["spread_max_m"]) < 6e-3
    # Aligned onto their mean duration (1.65 s) and fitted as one movement.
    assert response.json()["dmp"]["tau_s"] == pytest.approx(1.65, abs=1e-12)


@pytest.mark.parametrize(
    ("smoothing", "stored"), [("auto", "auto"), ("none", "none"), (0.05, 0.05), (None, "auto")]
)
def test_smoothing_is_stored_with_the_cmp(api: TestClient, smoothing, stored) -> None:
    extra = {} if smoothing is None else {"smoothing": smoothing}
    response = api.post(CMPS, json=_body([demonstration_body()], **extra))
    assert response.status_code == 201, response.text
    fit = response.json()["fit"]
    assert fit["smoothing"] == stored
    if stored == "none":  # the samples are taken as exact
        assert fit["noise_rms_m"] == 0.0


def test_the_single_demonstration_field_keeps_working(api: TestClient) -> None:
    response = api.post(CMPS, json=cmp_create_body(smoothing="auto"))
    assert response.status_code == 201, response.text
    assert response.json()["fit"]["n_demonstrations"] == 1


@pytest.mark.parametrize(
    ("change", "field", "detail"),
    [
        (
            lambda b: {**b, "demonstration": demonstration_body()},
            "demonstrations",
            "give demonstration (one) or demonstrations, not both",
        ),
        (
            lambda b: {k: v for k, v in b.items() if k != "demonstrations"},
            "demonstrations",
            "required: one or more demonstrations (or one demonstration)",
        ),
    ],
)
def test_exactly_one_of_the_two_fields(
    api: TestClient, database: Database, change, field: str, detail: str
) -> None:
    assert _refused(api, database, change(_body([demonstration_body()]))) == (field, detail)


def _decreasing_at(index: int) -> dict[str, Any]:
    demo = demonstration_body()
    demo["times"][index] = demo["times"][index - 2]
    return demo


@pytest.mark.parametrize(
    ("demonstrations", "field", "detail"),
    [
        (
            [demonstration_body(), _decreasing_at(7)],
            "demonstrations.1.times",
            "must be strictly increasing (sample 7)",
        ),
        (
            [
                demonstration_body(),
                demonstration_body(),
                {**demonstration_body(), "times": [0.0, 1.0, 2.0]},
            ],
            "demonstrations.2.positions",
            "expected shape (3, 3), got (120, 3)",
        ),
        (
            [demonstration_body(), demonstration_body(n_samples=10)],
            "demonstrations.1.positions",
            "10 samples is fewer than n_basis = 20",
        ),
    ],
)
def test_a_bad_demonstration_is_named_by_its_index(
    api: TestClient, database: Database, demonstrations, field: str, detail: str
) -> None:
    assert _refused(api, database, _body(demonstrations)) == (field, detail)


def test_bad_options_are_named(api: TestClient, database: Database) -> None:
    two = [demonstration_body(), demonstration_body(duration_s=1.2)]
    field, detail = _refused(api, database, _body(two, smoothing="none"))
    assert (field, detail) == (
        "smoothing",
        "'none' fits one demonstration; several need 'auto' or a window",
    )
    field, detail = _refused(api, database, _body(two, smoothing=0.01))  # 1.2 samples at 120 Hz
    assert field == "smoothing" and "it needs >= 5" in detail
    field, detail = _refused(api, database, _body(two, smoothing=11.0))  # beyond 10 s
    assert (field, detail) == (
        "smoothing",
        "Value error, a smoothing window must lie in (0, 10] s, got 11.0",
    )
    # The old field's errors keep their old names.
    bad = {**demonstration_body(), "times": demonstration_body()["times"][:-1]}
    assert _refused(api, database, cmp_create_body(demonstration=bad))[0] == (
        "demonstration.positions"
    )


def test_count_and_total_samples_are_bounded(api: TestClient, database: Database) -> None:
    many = [demonstration_body(n_samples=20)] * (MAX_DEMONSTRATIONS + 1)
    assert _refused(api, database, _body(many))[0] == "demonstrations"
    # Within each demonstration's bound (100,000) but beyond the total.
    per_demo = MAX_TOTAL_SAMPLES // 2 + 1
    times = np.linspace(0.0, 1.0, per_demo).tolist()
    demo = {"times": times, "positions": [list(HOME_M)] * per_demo}
    field, detail = _refused(api, database, _body([demo, demo]))
    assert field == "demonstrations"
    assert detail == (
        f"{2 * per_demo} samples in all; at most {MAX_TOTAL_SAMPLES} (resample the recordings)"
    )


def test_import_takes_a_file_without_a_fit(api: TestClient) -> None:
    cmp_id = api.post(CMPS, json=cmp_create_body()).json()["id"]
    document = api.get(f"{CMPS}/{cmp_id}/export").json()
    assert document["fit"] is not None
    older = {key: value for key, value in document.items() if key != "fit"}
    imported = api.post(f"{CMPS}/import", json=older)
    assert imported.status_code == 201, imported.text
    assert imported.json()["fit"] is None
    bad = {**document, "fit": {**document["fit"], "spread_max_m": [0.1, 0.2]}}
    response = api.post(f"{CMPS}/import", json=bad)
    assert response.status_code == 422, response.text
    assert response.json()["errors"][0]["field"] == "fit.spread_max_m"


def test_the_openapi_examples_are_stored(api: TestClient) -> None:
    schema = api.get("/api/v1/openapi.json").json()["components"]["schemas"]["CmpCreate"]
    examples = schema["examples"]
    assert {"demonstration", "demonstrations"} == {
        key for example in examples for key in example if key.startswith("demonstration")
    }
    for example in examples:
        response = api.post(CMPS, json=example)
        assert response.status_code == 201, response.text
        assert response.json()["fit"]["n_demonstrations"] == len(
            example.get("demonstrations", [None])
        )
