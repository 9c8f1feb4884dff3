// One control step of a CMP (Petric et al.) in C++17, header only, no MuJoCo: the arithmetic
// shared by the simulated exact engine (server/learning/native/cmp_loop.cc) and the robot-side
// runtime (cmpdb.runtime's compiled step, cmp_runtime.cc), and the header a C++ robot loop
// includes to run a CMP without Python.
//
//   e = p_d - p,  e_dot = p_dot_d - p_dot
//   tau_u = J^T (K_p e + K_d e_dot + K_i e_ddot) + N tau_0 + W psi_n                 (7, 8)
//   N tau_0 = tau_0 - J^T (J J^T + d I)^-1 J tau_0,  tau_0 = -K_n q_dot + K_q (q_0 - q)
//   eps = J^T (alpha_t e + beta_t e_dot)                                                  (13)
//   Q_i <- lambda Q_i + psi_i,  P_i = 1 / Q_i                                             (11)
//   w_ij <- w_ij + psi_i P_i eps_j, anti-windup at saturated motors                       (10)
//
// Each function keeps the operation order of the numpy code it stands for (impedance.py and
// learning_signal.py for the engine, cmpdb/runtime/numpy_step.py for cmp::runtime_step), so the
// two agree to rounding. Compile with -ffp-contract=off: a fused multiply-add rounds once
// where numpy rounds twice. J is row-major, Shape (3, nv); W row-major, Shape (M, N).

#ifndef CMPDB_CMP_STEP_H_
#define CMPDB_CMP_STEP_H_

#include <cmath>
#include <utility>

namespace cmp {

// x within +-limit, NaN left NaN (np.clip's result).
inline double clip(double x, double limit) {
  if (x < -limit) return -limit;
  if (x > limit) return limit;
  return x;
}

// The task-space forces [N]: eq. 7's K_p e + K_d e_dot and eq. 13's alpha_t e + beta_t e_dot.
inline void task_forces(const double e[3], const double e_dot[3], double kp_n_per_m,
                        double kd_ns_per_m, double alpha_t, double beta_t, double force[3],
                        double signal[3]) {
  for (int i = 0; i < 3; ++i) {
    force[i] = kp_n_per_m * e[i] + kd_ns_per_m * e_dot[i];
    signal[i] = alpha_t * e[i] + beta_t * e_dot[i];
  }
}

// (J^T f)_j [N m] for joint j.
inline double jt(const double* J, int nv, int j, const double f[3]) {
  return J[j] * f[0] + J[nv + j] * f[1] + J[2 * nv + j] * f[2];
}

// (W psi_n)_j of eq. 8 [N m]: row j of W against the normalized bases.
inline double tp_torque(const double* W_row, const double* psi_n, int N) {
  double s = 0.0;
  for (int n = 0; n < N; ++n) s += W_row[n] * psi_n[n];
  return s;
}

// A = J J^T + d I and rhs = J tau_0: the system of the null-space projector of eq. 7.
inline void damped_gram(const double* J, int nv, const double* tau_0, double damping_m2,
                        double A[3][3], double rhs[3]) {
  for (int r = 0; r < 3; ++r) {
    double s = 0.0;
    for (int j = 0; j < nv; ++j) s += J[r * nv + j] * tau_0[j];
    rhs[r] = s;
    for (int c = 0; c < 3; ++c) {
      double a = 0.0;
      for (int j = 0; j < nv; ++j) a += J[r * nv + j] * J[c * nv + j];
      A[r][c] = a + (r == c ? damping_m2 : 0.0);
    }
  }
}

// y = A^-1 b for a 3x3 A by Gaussian elimination with partial pivoting (LAPACK gesv's
// method, as numpy.linalg.solve uses: the engine's): A and b are overwritten.
inline void solve3(double A[3][3], double b[3], double y[3]) {
  int order[3] = {0, 1, 2};
  for (int c = 0; c < 3; ++c) {
    int pivot = c;
    for (int r = c + 1; r < 3; ++r) {
      if (std::fabs(A[order[r]][c]) > std::fabs(A[order[pivot]][c])) pivot = r;
    }
    std::swap(order[c], order[pivot]);
    const int rc = order[c];
    for (int r = c + 1; r < 3; ++r) {
      const int rr = order[r];
      const double f = A[rr][c] / A[rc][c];
      for (int j = c; j < 3; ++j) A[rr][j] -= f * A[rc][j];
      b[rr] -= f * b[rc];
    }
  }
  for (int c = 2; c >= 0; --c) {
    const int rc = order[c];
    double s = b[rc];
    for (int j = c + 1; j < 3; ++j) s -= A[rc][j] * y[j];
    y[c] = s / A[rc][c];
  }
}

// y = A^-1 r for the symmetric, already damped A (its upper triangle read) by its adjugate:
// the runtime's solve (cmpdb/runtime/nullspace.py, damped_solve), term for term.
inline void solve3_symmetric(const double A[3][3], const double r[3], double y[3]) {
  const double a00 = A[0][0], a01 = A[0][1], a02 = A[0][2];
  const double a11 = A[1][1], a12 = A[1][2], a22 = A[2][2];
  const double c00 = a11 * a22 - a12 * a12;
  const double c01 = a02 * a12 - a01 * a22;
  const double c02 = a01 * a12 - a02 * a11;
  const double c11 = a00 * a22 - a02 * a02;
  const double c12 = a01 * a02 - a00 * a12;
  const double c22 = a00 * a11 - a01 * a01;
  const double inv_det = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02);
  y[0] = (c00 * r[0] + c01 * r[1] + c02 * r[2]) * inv_det;
  y[1] = (c01 * r[0] + c11 * r[1] + c12 * r[2]) * inv_det;
  y[2] = (c02 * r[0] + c12 * r[1] + c22 * r[2]) * inv_det;
}

// Eq. 11 in the reciprocal Q = 1/P: Q_i <- decay_i Q_i + psi_i, then gain_i = psi_i P_i(k+1),
// the factor of eq. 10. decay_i is lambda where the basis is active, 1 where not.
inline void rls_gain(double* Q, const double* decay, const double* psi, int N, double* gain) {
  for (int n = 0; n < N; ++n) {
    Q[n] = Q[n] * decay[n] + psi[n];
    gain[n] = psi[n] / Q[n];
  }
}

// Eq. 10, w_j(k+1) = w_j(k) + gain eps_j for the M rows of W, with the anti-windup
// (docs/decisions/anti-windup.md): no push a saturated motor cannot give (|tau_j| past its
// limit and eps_j pushing the same way), and no weight past its motor's limit_w_nm[j].
// tau_nm: the unclipped command of the step.
inline void update_weights(double* W, int M, int N, const double* eps, const double* tau_nm,
                           const double* tau_max_nm, const double* gain, bool anti_windup,
                           const double* limit_w_nm) {
  for (int j = 0; j < M; ++j) {
    double e_j = eps[j];
    if (anti_windup && std::fabs(tau_nm[j]) > tau_max_nm[j] && e_j * tau_nm[j] > 0.0) e_j = 0.0;
    double* row = W + j * N;
    for (int n = 0; n < N; ++n) row[n] += e_j * gain[n];
    if (anti_windup) {
      for (int n = 0; n < N; ++n) row[n] = clip(row[n], limit_w_nm[j]);
    }
  }
}

// -- the robot side: one step of cmpdb.runtime.CmpRuntime -------------------------------------

// What cmp::runtime_step reads and writes. Plain data (the C ABI of cmp_runtime.cc passes it
// as is): the caller owns every array.
struct RuntimeArgs {
  int n_joints;        // M
  int n_basis;         // N
  int anti_windup;     // the engine's rule at saturated motors (eq. 10)
  int nullspace;       // K_n or K_q != 0: eq. 7's null-space term
  double kp_n_per_m, kd_ns_per_m, kn_nms_per_rad, ki, kq_nm_per_rad;  // eq. 7
  double alpha_t, beta_t;                                              // eq. 13
  double lam;                                                          // eq. 11
  double rate_per_s;       // 1 / dt: e_ddot from the step before's p_dot
  double pinv_damping_m2;  // d of the null-space projector
  const double* tau_max_nm;   // (M,) the motors' limits, also the bound of W's rows
  double* W;                  // (M, N) eq. 8's weights, updated in place
  double* Q;                  // (N,) 1 / P of eq. 11, updated in place
  const double* gain_scale;   // (N,) eq. 10's gain times it (the opt-in gain floor), or nullptr
  const double* p_m;          // (3,) end effector
  const double* p_dot_m_s;    // (3,)
  const double* J;            // (3, M) [m/rad] position Jacobian
  const double* q_rad;        // (M,)
  const double* q_dot_rad_s;  // (M,)
  const double* p_dot_prev_m_s;  // (3,) p_dot of the step before (0 before the first)
  const double* kq_q_rest_nm;    // (M,) K_q q_0 of the posture spring
  double* tau_nm;    // (M,) out: the command, clipped to the motors
  double* scratch;   // (2 M + N) eps, the unclipped command, eq. 10's gain
  double error_m;    // out: ||e||
};

enum RuntimeFlags {
  kLearn = 1,        // in: apply eq. 10-11 (learning on, within the execution)
  kSpringReady = 2,  // in: q_0 known (kq_q_rest_nm holds K_q q_0); else the spring adds 0 q
  kBadInput = 4,     // out: a NaN or Inf in p, p_dot, J, q or q_dot (the caller names it)
  kDiverged = 8,     // out: the command or eps is not finite (for finite inputs: overflow)
  kSaturated = 16,   // out: some |tau_j| past its limit (tau_nm holds the clipped command)
};

// One step: desired row (9,) = p_d [m], p_dot_d [m/s], p_ddot_d [m/s^2]; psi_n (N,) the
// normalized bases of eq. 8, psi (N,) the raw ones of eq. 10-11 (0 where inactive), decay (N,)
// Q's factor (nullptr: lambda where psi > 0, else 1). Learns only where nothing is flagged and
// ||e|| <= max_error_m (the caller's watchdog): W and Q change only then. Returns the flags.
inline int runtime_step(RuntimeArgs& a, const double* row, const double* psi_n, const double* psi,
                        const double* decay, int mode, double max_error_m) {
  const int M = a.n_joints, N = a.n_basis;
  const double* p = a.p_m;
  const double* v = a.p_dot_m_s;
  const double* J = a.J;
  double e[3], e_dot[3], force[3], signal[3];
  for (int i = 0; i < 3; ++i) {
    e[i] = row[i] - p[i];
    e_dot[i] = row[3 + i] - v[i];
  }
  int flags = 0;
  // Any NaN or Inf argument reaches one of the numpy runtime's checks, which then names it:
  // each value checked here says the same, and nothing is learned.
  const double* q = a.q_rad;
  const double* qd = a.q_dot_rad_s;
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(p[i]) || !std::isfinite(v[i])) flags |= kBadInput;
  }
  for (int j = 0; j < M; ++j) {
    const bool ok = std::isfinite(q[j]) && std::isfinite(qd[j]) && std::isfinite(J[j]) &&
                    std::isfinite(J[M + j]) && std::isfinite(J[2 * M + j]);
    if (!ok) flags |= kBadInput;
  }
  a.error_m = std::sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
  task_forces(e, e_dot, a.kp_n_per_m, a.kd_ns_per_m, a.alpha_t, a.beta_t, force, signal);
  if (a.ki != 0.0) {  // the acceleration of this step is not known before its torque
    for (int i = 0; i < 3; ++i) {
      force[i] += a.ki * (row[6 + i] - (v[i] - a.p_dot_prev_m_s[i]) * a.rate_per_s);
    }
  }
  double* eps = a.scratch;
  double* tau = a.scratch + M;
  double* gain = a.scratch + 2 * M;
  if (a.nullspace) {  // tau_0 first in eps's place; eq. 7's J^T folded into the force
    double* tau_0 = eps;
    const double kn = a.kn_nms_per_rad, kq = a.kq_nm_per_rad;
    for (int j = 0; j < M; ++j) {
      if (kq == 0.0) {
        tau_0[j] = -kn * qd[j];
      } else if (mode & kSpringReady) {
        tau_0[j] = -kq * q[j] + -kn * qd[j] + a.kq_q_rest_nm[j];
      } else {  // q_0 = q at this step: the spring adds 0, and 0 q carries a NaN in q
        tau_0[j] = 0.0 * q[j] + -kn * qd[j];
      }
    }
    double A[3][3], rhs[3], y[3];
    damped_gram(J, M, tau_0, a.pinv_damping_m2, A, rhs);
    solve3_symmetric(A, rhs, y);
    for (int i = 0; i < 3; ++i) force[i] = force[i] - y[i];
    for (int j = 0; j < M; ++j) tau[j] = jt(J, M, j, force) + tp_torque(a.W + j * N, psi_n, N);
    for (int j = 0; j < M; ++j) tau[j] = tau[j] + tau_0[j];
  } else {
    for (int j = 0; j < M; ++j) tau[j] = jt(J, M, j, force) + tp_torque(a.W + j * N, psi_n, N);
  }
  bool saturated = false;
  for (int j = 0; j < M; ++j) {
    eps[j] = jt(J, M, j, signal);
    if (!std::isfinite(tau[j]) || !std::isfinite(eps[j])) flags |= kDiverged;
    if (std::fabs(tau[j]) > a.tau_max_nm[j]) saturated = true;
  }
  if (saturated) flags |= kSaturated;
  for (int j = 0; j < M; ++j) a.tau_nm[j] = clip(tau[j], a.tau_max_nm[j]);
  if ((flags & (kBadInput | kDiverged)) || a.error_m > max_error_m || !(mode & kLearn)) {
    return flags;
  }
  if (decay != nullptr) {
    rls_gain(a.Q, decay, psi, N, gain);
  } else {  // off the grid: the factor from psi, as the runtime forms it
    for (int n = 0; n < N; ++n) {
      a.Q[n] = a.Q[n] * (psi[n] > 0.0 ? a.lam : 1.0) + psi[n];
      gain[n] = psi[n] / a.Q[n];
    }
  }
  if (a.gain_scale != nullptr) {  // the runtime's psi / Q * scale, in its order
    for (int n = 0; n < N; ++n) gain[n] = gain[n] * a.gain_scale[n];
  }
  update_weights(a.W, M, N, eps, tau, a.tau_max_nm, gain, a.anti_windup != 0, a.tau_max_nm);
  return flags;
}

}  // namespace cmp

#endif  // CMPDB_CMP_STEP_H_
