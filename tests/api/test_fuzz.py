"""Issue 12: schemathesis against the app's own OpenAPI, in process (ASGI, lifespan run).

Stateless: every operation, seed ``SEED``, derandomized, through schemathesis' examples,
coverage and fuzzing phases; fuzzing draws ``MAX_EXAMPLES`` cases (an operation without
parameters or body has only a few distinct requests, and gets those). Stateful: ``SCENARIOS``
chains of up to ``STEPS`` calls along the links schemathesis infers from the schema (POST
/cmps -> GET/PATCH/DELETE /cmps/{cmp_id}, POST /jobs -> GET /jobs/{job_id}, cancel, events;
POST /keys -> DELETE /keys/{key_id}...) and the OpenAPI's own link POST /cmps -> POST /jobs.
Checks: schemathesis' defaults less ``CHECKS_OFF``, each with its reason.

The app: SQLite in a temporary folder, open loopback mode (no keys), job runner "none" (jobs
stay queued), viewer off. The schema is loaded at import, as schemathesis documents it:
``schemathesis.pytest.from_fixture`` fails on pytest 9 (it sets ``Function._nodeid``).
"""

from __future__ import annotations

import tempfile
from collections import Counter
from collections.abc import Iterator

import hypothesis
import pytest
import schemathesis
from fastapi.testclient import TestClient
from schemathesis import Case, GenerationMode, Response

from server import access
from server.api.cache import PublicJsonCache
from server.api.main import create_app
from server.learning.generalize import GprCache
from server.settings import Settings
from tests.conftest import empty_tables
from tests.utils import cheap_key_hasher, circle_queries, cmp_create_body, synthetic_learned_cmp

pytestmark = pytest.mark.slow  # ~90 s of fuzzing: not in make test-fast

SEED = 12
MAX_EXAMPLES = 50
SCENARIOS = 100
STEPS = 20
CHECKS_OFF = {
    # Open mode serves every loopback request without a key, by design (server.access);
    # keyed mode has its own tests (test_auth.py).
    "ignored_auth": "open mode needs no key",
    # JSON Schema cannot say all the API checks: a known robot, strictly increasing times, a
    # reachable goal... The clear 422 naming the field is the answer owed there. (The check
    # also takes 2**63 + 999 for a valid int64: JSON Schema compares it as a float.)
    "positive_data_acceptance": "422s beyond JSON Schema",
}
CONFIG = schemathesis.Config.from_dict(
    {
        "seed": SEED,
        "generation": {
            "max-examples": MAX_EXAMPLES,
            "deterministic": True,
            "database": "none",
            "with-security-parameters": False,  # open mode: no Authorization header
        },
        "checks": {name: {"enabled": False} for name in CHECKS_OFF},
        "operations": [
            {
                # GET, PATCH and DELETE /cmps/import reach /cmps/{cmp_id} (so Allow lists
                # them), whose 422 names cmp_id: "import" is not an id, and any non-integer
                # id is a 422 (test_errors), not a 404 or 405.
                "include-path": "/api/v1/cmps/import",
                "checks": {
                    "unsupported_method": {"enabled": False},
                    "allow_header_conformance": {"enabled": False},
                },
            }
        ],
        "request-timeout": 10,
        # A queued job's event stream stays open (nothing runs the job): read its first event
        # and hang up. A finished job's stream ends by itself; an unknown job's is a 404.
        "max-stream-events": 1,
    }
)


class _OpenMode(access.KeyStore):
    """Open mode that a key made by the fuzzer does not end. (The service's does: once a key
    exists every request needs one, and the rest of the run would be 401s that test nothing.)"""

    def required(self) -> bool:
        return False


_folder = tempfile.TemporaryDirectory(prefix="cmpdb-fuzz-")
_url = f"sqlite:///{_folder.name}/cmpdb.sqlite3"
app = create_app(Settings(database_url=_url, viewer_port=0, job_runner="none"))
app.state.keys = _OpenMode(app.state.db, always_required=False)
schema = schemathesis.openapi.from_asgi("/api/v1/openapi.json", app, config=CONFIG)
LABELS = {
    f"{method.upper()} {path}" for path, item in app.openapi()["paths"].items() for method in item
}
#: Requests sent per operation (stateless), and per (operation, status) (stateful).
CASES: Counter[str] = Counter()
STATEFUL: Counter[tuple[str, int]] = Counter()


@pytest.fixture(scope="module", autouse=True)
def _cheap_key_hashes() -> Iterator[None]:
    # argon2 as the service has it takes ~0.2 s a key, and the fuzzer makes ~150 keys.
    with pytest.MonkeyPatch.context() as patch:
        cheap = cheap_key_hasher()
        patch.setattr(access, "_HASHER", cheap)
        yield


@pytest.fixture(scope="module", autouse=True)
def _learned_cmps() -> None:
    """Four learned CMPs on a 10 cm circle: reads of small ids hit rows, and POST
    /generalize (its examples: coman_arm, a 2-D query) fits and queries a GPR."""
    client = TestClient(app)  # no lifespan: schemathesis runs it
    for i, c in enumerate(circle_queries(4, radius_m=0.1)):
        cmp = synthetic_learned_cmp(c).to_dict()
        document = {
            "schema_version": 1,
            "robot": "coman_arm",
            "name": f"learned {i}",
            "query_space": "goal_offset",
            "query": cmp["c"],
            "dmp": cmp["dmp"],
            "tp": cmp["tp"],
            "status": "learned",
        }
        client.post("/api/v1/cmps/import", json=document).raise_for_status()


def test_schemathesis_reads_every_operation() -> None:
    # An operation it cannot read would be an error item; one it drops would escape.
    assert {result.ok().label for result in schema.get_all_operations()} == LABELS


@schema.parametrize()
def test_operation(case: Case) -> None:
    CASES[case.operation.label] += 1
    case.call_and_validate()


def test_every_operation_got_its_examples(request: pytest.FixtureRequest) -> None:
    selected = {item.name for item in request.session.items}
    if not {f"test_operation[{label}]" for label in LABELS} <= selected:
        pytest.skip("counts when every operation is fuzzed in this session")
    assert set(CASES) == LABELS
    inputs = {
        f"{method.upper()} {path}": bool(operation.get("parameters")) or "requestBody" in operation
        for path, item in app.openapi()["paths"].items()
        for method, operation in item.items()
    }
    few = {label: n for label, n in CASES.items() if inputs[label] and n < MAX_EXAMPLES}
    assert not few, f"fewer than {MAX_EXAMPLES} requests"


_VALID = cmp_create_body()
#: What random data hardly ever gets right in a CMP: a robot's name, a demonstration that
#: fits n_basis, a query within the robot's reach.
_MADE_VALID = ("robot", "demonstration", "query", "n_basis")


class Workflow(schema.as_state_machine()):  # type: ignore[misc]
    scenarios = 0

    def setup(self) -> None:
        # Each scenario starts from empty tables: what Hypothesis draws depends on the
        # answers (a link has a value to follow or not), and a replay must get the same ones.
        empty_tables(app.state.db)
        app.state.cmp_cache = PublicJsonCache()  # ids are reused: drop the old bodies
        app.state.gpr_cache = GprCache()
        type(self).scenarios += 1

    def before_call(self, case: Case) -> None:
        # Without a stored CMP the links have nothing to follow: a positive POST /cmps gets
        # the valid body's _MADE_VALID fields; its name, query_space and metadata stay fuzzed.
        if (
            case.operation.label == "POST /api/v1/cmps"
            and case.meta is not None
            and case.meta.generation.mode is GenerationMode.POSITIVE
            and isinstance(case.body, dict)
        ):
            case.body.update({key: _VALID[key] for key in _MADE_VALID})
            # One of demonstration and demonstrations (the valid body has the first).
            case.body.pop("demonstrations", None)

    def after_call(self, response: Response, case: Case) -> None:
        super().after_call(response, case)
        STATEFUL[(case.operation.label, response.status_code)] += 1


def test_stateful() -> None:
    Workflow.run(
        settings=hypothesis.settings(
            max_examples=SCENARIOS,
            stateful_step_count=STEPS,
            derandomize=True,
            database=None,
            deadline=None,
            suppress_health_check=list(hypothesis.HealthCheck),
            phases=[hypothesis.Phase.generate, hypothesis.Phase.shrink],
        )
    )
    steps = sum(STATEFUL.values())
    print(f"stateful: {Workflow.scenarios} scenarios, {steps} steps")
    for (label, status), n in sorted(STATEFUL.items()):
        print(f"  {label} {status}: {n}")
    assert Workflow.scenarios >= SCENARIOS
    # The links were followed: a CMP was made, then read and changed; a job queued for it.
    followed = {
        ("POST /api/v1/cmps", 201),
        ("GET /api/v1/cmps/{cmp_id}", 200),
        ("PATCH /api/v1/cmps/{cmp_id}", 200),
        ("POST /api/v1/jobs", 202),
    }
    assert followed <= set(STATEFUL)
