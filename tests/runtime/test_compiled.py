"""The runtime's compiled step (cmp_step.h via cmpdb.runtime.native) against its numpy step.

Both are driven by the same inputs, an arm's own (the engine's step log of coman_arm reaches),
and must agree to 1e-12 relative in every command, the weights W and eq. 11's P after every
execution, and exactly in e_p (eq. 14: the same ||e|| sums, the same operations), with the
opt-in gain floor as without. Measured (largest over the cases here): 8e-16 of a command,
2e-16 of W. The gap is the order of the
sums in J^T f and W psi (numpy's BLAS against a loop), not a different computation.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cmpdb.runtime import CmpRuntime, RuntimeGains, WatchdogError, native
from server.learning.demos import reach_dmp
from server.learning.errors import InvalidInputError
from server.learning.params import learning_params
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import plans_for
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.step_log import StepLog
from tests.utils import build_failure

REL = 1e-12  # of the largest entry of the command, W or P compared


_UNBUILT = build_failure(native)
needs_core = pytest.mark.skipif(
    _UNBUILT is not None, reason=f"the compiled step does not build here: {_UNBUILT}"
)


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


@pytest.fixture(scope="module")
def reach(coman):
    """(plan, per-step inputs (p, p_dot, J, q, q_dot)) of one simulated learning execution."""
    params = learning_params(coman)
    (plan,) = plans_for(coman, [reach_dmp(coman, [0.1, 0.0, 0.05])])
    log = StepLog()
    engine = PerStepEngine(ImpedancePlant(coman, coman.gains["low"]), params.gains, step_log=log)
    regression = RecursiveRegression(np.zeros((coman.dof, plan.n_basis)), lam=params.lam)
    engine.run([plan], [regression], [True])
    return plan, log.runtime_inputs()[: plan.n_steps]


def _gains(coman, **changes) -> RuntimeGains:
    g, params = coman.gains["low"], learning_params(coman)
    base = RuntimeGains(
        kp_n_per_m=g.kp_n_per_m,
        kd_ns_per_m=g.kd_ns_per_m,
        kn_nms_per_rad=g.kn_nms_per_rad,
        alpha_t=params.alpha_t,
        beta_t=params.beta_t,
        lam=params.lam,
    )
    return base.with_(**changes)


def _pair(coman, plan, **kwargs) -> tuple[CmpRuntime, CmpRuntime]:
    kwargs.setdefault("tau_max_nm", coman.torque_limit_nm)
    pair = tuple(CmpRuntime(plan.dmp, native=n, **kwargs) for n in (True, False))
    assert [r.runs_native for r in pair] == [True, False]
    return pair


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(float(np.abs(b).max()), 1e-300))


def _drive(pair, plan, inputs, *, executions: int = 3, offset: float = 0.0, hold: int = 0):
    """``executions`` executions on both runtimes, every step compared; ``offset`` moves the
    times off the grid by that fraction of a step; ``hold`` steps more past the end. Returns
    the largest gap of a command and every command of the compiled runtime."""
    worst, commands = 0.0, []
    times = [(k + offset) * plan.dt_s for k in range(len(inputs))]
    times += [(len(inputs) + j) * plan.dt_s for j in range(hold)]
    for _ in range(executions):
        for runtime in pair:
            runtime.new_execution()
        for i, t in enumerate(times):
            args = inputs[min(i, len(inputs) - 1)]
            compiled, reference = (r.step(t, *args) for r in pair)
            worst = max(worst, _rel(compiled, reference))
            commands.append(compiled)
        a, b = pair
        assert _rel(a.w_nm, b.w_nm) <= REL
        assert _rel(a.P, b.P) <= REL
        assert a.e_p_m == b.e_p_m and a.steps == b.steps and a.state == b.state
    assert worst <= REL, worst
    return worst, np.array(commands)


@needs_core
@pytest.mark.parametrize(
    "changes",
    [
        {},  # the arm's gains: K_n's null-space damping
        {"kn_nms_per_rad": 0.0},  # no null-space term
        {"kq_nm_per_rad": 5.0, "ki": 2.0},  # the posture spring and e_ddot
    ],
    ids=["damping", "no-nullspace", "spring-and-ki"],
)
def test_learning_executions_agree(coman, reach, changes) -> None:
    plan, inputs = reach
    pair = _pair(coman, plan, gains=_gains(coman, **changes))
    _drive(pair, plan, inputs)
    assert np.abs(pair[0].w_nm).max() > 0.1  # N m: it learned


@needs_core
def test_the_gain_floor_agrees(coman, reach) -> None:
    """The opt-in floor of one execution's eq. 10 gain (docs/decisions/execution-gain-floor.md):
    its per-basis factor, formed once per execution in Python, scales psi / Q in both steps."""
    plan, inputs = reach
    pair = _pair(coman, plan, gains=_gains(coman, gain_floor=True))
    _drive(pair, plan, inputs)
    plain = _pair(coman, plan, gains=_gains(coman))  # eq. 10-11 as written
    _drive(plain, plan, inputs)
    # From P_0 the first execution's gains are above K_p / alpha_t; the 2nd and 3rd are lifted
    assert _rel(pair[1].w_nm, plain[1].w_nm) > 1e-3  # measured 0.33 (factors up to 3.5)
    np.testing.assert_array_equal(pair[1].P, plain[1].P)  # eq. 11 is the paper's either way


@needs_core
@pytest.mark.parametrize("anti_windup", [True, False])
def test_saturated_motors_agree(coman, reach, anti_windup) -> None:
    # W psi_n = 1.2 tau_max (the normalized bases sum to 1): every motor starts saturated.
    plan, inputs = reach
    w0 = np.outer(1.2 * coman.torque_limit_nm, np.ones(plan.n_basis))
    gains = _gains(coman, alpha_t=400.0, beta_t=40.0, anti_windup=anti_windup)
    # given column-major: the compiled step reads W row by row from the runtime's own copy
    pair = _pair(coman, plan, gains=gains, w0_nm=np.asfortranarray(w0))
    _, commands = _drive(pair, plan, inputs, executions=2)
    limit = coman.torque_limit_nm
    assert np.any(np.abs(commands) == limit)  # clipped: the case is the one it is named for
    if anti_windup:
        assert np.all(np.abs(pair[0].w_nm) <= limit[:, None])


@needs_core
def test_times_off_the_grid_and_past_the_end_agree(coman, reach) -> None:
    # (k + 0.37) dt: every step interpolated, the bases at s(t) and eq. 11's factor formed
    # from them; then 50 steps holding the goal, not learning.
    plan, inputs = reach
    pair = _pair(coman, plan, gains=_gains(coman, kq_nm_per_rad=5.0))
    _drive(pair, plan, inputs, executions=2, offset=0.37, hold=50)
    assert pair[0].state == "finished"


@needs_core
@pytest.mark.parametrize("where", [(0, 1), (1, 0), (2, 5), (3, 2), (4, 0)])
def test_bad_input_raises_alike_and_changes_nothing(coman, reach, where) -> None:
    plan, inputs = reach
    pair = _pair(coman, plan, gains=_gains(coman, kq_nm_per_rad=5.0))
    for runtime in pair:
        for k in range(3):
            runtime.step(k * plan.dt_s, *inputs[k])
    argument, index = where
    args = [np.array(a, dtype=float) for a in inputs[3]]
    args[argument].flat[index] = np.nan
    raised = []
    for runtime in pair:
        before = (runtime.w_nm, runtime.P, runtime.e_p_m, runtime.steps)
        with pytest.raises(InvalidInputError) as info:
            runtime.step(3 * plan.dt_s, *args)
        raised.append(str(info.value))
        after = (runtime.w_nm, runtime.P, runtime.e_p_m, runtime.steps)
        assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))
    assert raised[0] == raised[1]


@needs_core
def test_the_watchdog_trips_alike(coman, reach) -> None:
    plan, inputs = reach
    pair = _pair(coman, plan, gains=_gains(coman), max_error_m=0.002)
    p, *rest = inputs[5]
    for runtime in pair:
        w = runtime.w_nm
        with pytest.raises(WatchdogError):
            runtime.step(5 * plan.dt_s, p + np.array([0.003, 0.0, 0.0]), *rest)
        assert runtime.state == "tripped"
        assert np.array_equal(runtime.w_nm, w)


def test_cmpdb_native_0_selects_numpy(coman, reach, monkeypatch) -> None:
    plan, _ = reach
    monkeypatch.setenv("CMPDB_NATIVE", "0")
    kwargs = {"tau_max_nm": coman.torque_limit_nm, "gains": _gains(coman)}
    assert not CmpRuntime(plan.dmp, **kwargs).runs_native
    if _UNBUILT is None:  # asked for by name, it runs compiled all the same
        assert CmpRuntime(plan.dmp, native=True, **kwargs).runs_native


def test_native_true_where_unavailable_raises_and_none_falls_back(
    coman, reach, monkeypatch, caplog
) -> None:
    plan, _ = reach

    def fails() -> None:
        raise native.NativeUnavailableError("no C++ compiler (a test's)")

    monkeypatch.setattr(native, "_state", {})
    monkeypatch.setattr(native, "load", fails)
    monkeypatch.setenv("CMPDB_NATIVE", "1")
    kwargs = {"tau_max_nm": coman.torque_limit_nm, "gains": _gains(coman)}
    with caplog.at_level("WARNING", logger="cmpdb.runtime.native"):
        assert not CmpRuntime(plan.dmp, **kwargs).runs_native
        assert not CmpRuntime(plan.dmp, native=None, **kwargs).runs_native
        with pytest.raises(InvalidInputError, match=r"native.*unavailable.*a test's"):
            CmpRuntime(plan.dmp, native=True, **kwargs)
    ours = [r for r in caplog.records if r.name == "cmpdb.runtime.native"]
    assert len(ours) == 1 and "runs numpy" in ours[0].getMessage()  # once, not per runtime


@needs_core
def test_the_build_is_cached_by_source_and_header(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CMPDB_NATIVE_CACHE", str(tmp_path))
    built = native.build()
    assert built.parent == tmp_path and built.name.startswith("cmp_runtime-")
    stamp = built.stat().st_mtime_ns
    assert native.build() == built and built.stat().st_mtime_ns == stamp
    assert [p.name for p in tmp_path.iterdir()] == [built.name]  # no temporary left
    header = tmp_path / "cmp_step.h"
    header.write_bytes(native.HEADER.read_bytes() + b"// another version\n")
    monkeypatch.setattr(native, "HEADER", header)
    assert native.build().name != built.name  # the header's bytes are in the key


@needs_core
def test_the_compiled_step_loads_no_mujoco(coman, reach) -> None:
    plan, _ = reach
    probe = (
        "import sys, numpy as np\n"
        "from cmpdb.runtime import CmpRuntime, RuntimeGains\n"
        "from server.learning.dmp import Dmp\n"
        f"dmp = Dmp.from_dict({plan.dmp.to_dict()!r})\n"
        "r = CmpRuntime(dmp, tau_max_nm=np.full(4, 50.0), native=True,\n"
        "               gains=RuntimeGains(500.0, 40.0, 1.0, 300.0, 150.0))\n"
        "p = r.reference.desired[0, :3]\n"
        "r.step(0.0, p, np.zeros(3), np.eye(3, 4) * 0.1, np.zeros(4), np.zeros(4))\n"
        "print(r.runs_native, [m for m in ('mujoco', 'scipy') if m in sys.modules])\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True []"


_PROGRAM = """
#include <cstdio>
#include "cmp_step.h"
int main() {{
  double W[] = {{{W}}}, Q[] = {{{Q}}}, tau_max[] = {{{tau_max}}};
  double p[] = {{{p}}}, p_dot[] = {{{p_dot}}}, J[] = {{{J}}}, q[] = {{{q}}}, q_dot[] = {{{q_dot}}};
  double row[] = {{{row}}}, psi_n[] = {{{psi_n}}}, psi[] = {{{psi}}}, decay[] = {{{decay}}};
  double kq_q_rest[] = {{{kq_q_rest}}}, p_dot_prev[3] = {{0.0, 0.0, 0.0}};
  double tau[{M}], scratch[2 * {M} + {N}];
  cmp::RuntimeArgs a{{}};
  a.n_joints = {M};
  a.n_basis = {N};
  a.anti_windup = 1;
  a.nullspace = 1;
  a.kp_n_per_m = {kp};
  a.kd_ns_per_m = {kd};
  a.kn_nms_per_rad = {kn};
  a.kq_nm_per_rad = {kq};
  a.alpha_t = {alpha_t};
  a.beta_t = {beta_t};
  a.lam = {lam};
  a.rate_per_s = {rate};
  a.pinv_damping_m2 = {damping};
  a.tau_max_nm = tau_max;
  a.W = W;
  a.Q = Q;
  a.p_m = p;
  a.p_dot_m_s = p_dot;
  a.J = J;
  a.q_rad = q;
  a.q_dot_rad_s = q_dot;
  a.p_dot_prev_m_s = p_dot_prev;
  a.kq_q_rest_nm = kq_q_rest;
  a.tau_nm = tau;
  a.scratch = scratch;
  const int flags = cmp::runtime_step(a, row, psi_n, psi, decay, cmp::kLearn | cmp::kSpringReady,
                                      {max_error});
  std::printf("%d %.17g\\n", flags, a.error_m);
  for (double x : tau) std::printf("%.17g\\n", x);
  for (double x : W) std::printf("%.17g\\n", x);
  for (double x : Q) std::printf("%.17g\\n", x);
}}
"""


def _literal(values) -> str:
    return ", ".join(repr(float(x)) for x in np.asarray(values, dtype=float).reshape(-1))


def test_a_cpp_loop_including_the_header_steps_as_the_runtime(coman, reach, tmp_path) -> None:
    # The header on its own, as a robot's C++ loop would include it: one step mid-reach with
    # a learned TP, the posture spring and eq. 11's P, against the numpy runtime's step.
    try:
        cxx = native.compiler()
    except native.NativeUnavailableError as exc:
        pytest.skip(f"no C++ compiler: {exc}")
    plan, inputs = reach
    rng = np.random.default_rng(27)
    gains = _gains(coman, kq_nm_per_rad=5.0)
    M, N, k = coman.dof, plan.n_basis, 400
    q_rest = inputs[0][3] + rng.normal(0.0, 0.05, M)
    runtime = CmpRuntime(
        plan.dmp,
        tau_max_nm=coman.torque_limit_nm,
        gains=gains,
        w0_nm=rng.normal(0.0, 2.0, (M, N)),
        covariance=rng.uniform(0.2, 1.0, N),
        q_rest_rad=q_rest,
        native=False,
    )
    W0, Q0 = runtime.w_nm, 1.0 / runtime.P
    ref = runtime.reference
    p, p_dot, J, q, q_dot = inputs[k]
    source = _PROGRAM.format(
        W=_literal(W0),
        Q=_literal(Q0),
        tau_max=_literal(coman.torque_limit_nm),
        p=_literal(p),
        p_dot=_literal(p_dot),
        J=_literal(J),
        q=_literal(q),
        q_dot=_literal(q_dot),
        row=_literal(ref.desired[k]),
        psi_n=_literal(ref.psi_normalized[k]),
        psi=_literal(ref.rls_psi[k]),
        decay=_literal(np.where(ref.rls_psi[k] > 0.0, gains.lam, 1.0)),
        kq_q_rest=_literal(gains.kq_nm_per_rad * q_rest),
        M=M,
        N=N,
        kp=repr(gains.kp_n_per_m),
        kd=repr(gains.kd_ns_per_m),
        kn=repr(gains.kn_nms_per_rad),
        kq=repr(gains.kq_nm_per_rad),
        alpha_t=repr(gains.alpha_t),
        beta_t=repr(gains.beta_t),
        lam=repr(gains.lam),
        rate=repr(1.0 / ref.dt_s),
        damping=repr(1e-6),
        max_error=repr(runtime.max_error_m),
    )
    (tmp_path / "loop.cc").write_text(source)
    program = tmp_path / "loop"
    build = [cxx, "-std=c++17", "-O2", "-ffp-contract=off", f"-I{native.HEADER.parent}"]
    done = subprocess.run(
        [*build, str(tmp_path / "loop.cc"), "-o", str(program)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    out = subprocess.run([str(program)], capture_output=True, text=True, timeout=30, check=True)
    head, *numbers = out.stdout.split("\n")[:-1]
    flags, error_m = head.split()
    values = np.array(numbers, dtype=float)
    tau, W, Q = values[:M], values[M : M + M * N].reshape(M, N), values[M + M * N :]

    want = runtime.step(ref.times_s[k], p, p_dot, J, q, q_dot)
    assert int(flags) & ~native.SATURATED == 0
    assert float(error_m) == runtime.e_p_m  # the same operations: the same ||e||
    assert _rel(tau, want) <= REL
    assert _rel(W, runtime.w_nm) <= REL and np.abs(W - W0).max() > 0.0  # it learned
    assert _rel(Q, 1.0 / runtime.P) <= REL
