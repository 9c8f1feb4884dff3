// The per-step loop of the exact engine (sim/engine.py, PerStepEngine._run_group) in C++17:
// eq. 7's command, eq. 13's learning signal and eq. 10's weight update at every control step
// of B simulations, around mj_step1 / mj_step2, with no Python between the steps.
//
// Same arithmetic as the numpy path (server/learning/impedance.py, learning_signal.py), so the
// two agree to rounding (tests/learning/test_native_core.py); the per-step CMP math is
// cmpdb/runtime/native/cmp_step.h's, which the robot-side runtime's compiled step shares.
// Each simulation owns its MjData and its weights, so simulations are independent: a thread
// runs whole simulations, step after step, and no step waits for another simulation.
//
// Built and loaded by server/learning/native/__init__.py (ctypes); the struct below is
// mirrored there field by field.

#include <mujoco/mujoco.h>

#include "cmp_step.h"

#include <atomic>
#include <cmath>
#include <cstring>
#include <thread>
#include <vector>

namespace {

struct CmpGroup {
  const mjModel* model;
  mjData** datas;           // (B,) one MjData per simulation
  int nsim;                 // B
  int n_steps;              // L
  int n_joints;             // M == nv == nq == nu
  int n_basis;              // N
  int nthread;
  int key_home;             // keyframe every simulation starts from (its other state)
  int site_ee;              // end-effector site
  int learning;             // eq. 13 computed at all (some simulation learns)
  int anti_windup;
  int learn_in_contact;
  int touches;              // the scene has environment bodies: read contact forces
  double dt_s;
  double kp_n_per_m, kd_ns_per_m, kn_nms_per_rad, ki, kq_nm_per_rad;
  double alpha_t, beta_t;   // eq. 13
  double pinv_damping_m2;
  // Per simulation b, one array each (the plan's own, no copy into a batch layout):
  const double* const* p_d_m;          // [b] (L, 3)
  const double* const* p_dot_d_m_s;    // [b] (L, 3)
  const double* const* p_ddot_d_m_s2;  // [b] (L, 3)
  const double* const* psi_n;          // [b] (L, N) normalized bases, eq. 8
  const double* const* step_gain;      // [b] (L, N) psi P(k+1) of eq. 10 (zero: no learning)
  const double* q0_rad;      // (B, nq) start postures (also the posture spring's q_0)
  const double* tau_max_nm;  // (M,)
  const double* limit_w_nm;  // (B, M) anti-windup bound on a row of W (inf: fixed TP)
  const signed char* geom_side;  // (ngeom,) +1 robot, -1 environment, 0 other (contact.py)
  const signed char* on_chain;   // (nv,) 1 where the joint moves the end effector's body
  double* W;                 // (B, M, N) in place
  // Records per simulation, (B, L, ...): threads on neighbouring simulations write to
  // different cache lines (in (L, B, ...) they shared one at every step).
  double* p_rec_m;           // (B, L, 3)
  double* q_rec_rad;         // (B, L, nq)
  double* tau_rec_nm;        // (B, L, M), the command saturated: what the motors apply
  double* force_rec_n;       // (B, L)
  int* failed;               // (B,)
};

// |net contact force on the robot from the scene| during the last step [N] (contact.py).
double contact_force_n(const CmpGroup& g, const mjData* d) {
  double total[3] = {0.0, 0.0, 0.0};
  mjtNum f6[6];
  for (int i = 0; i < d->ncon; ++i) {
    const mjContact& c = d->contact[i];
    if (c.geom[0] < 0 || c.geom[1] < 0) continue;  // a flex contact: neither robot nor scene
    const int s1 = g.geom_side[c.geom[0]], s2 = g.geom_side[c.geom[1]];
    if (s1 * s2 != -1 || c.efc_address < 0) continue;  // not robot-vs-scene, or inactive
    mj_contactForce(g.model, d, i, f6);
    for (int j = 0; j < 3; ++j) {  // frame^T f: the contact frame's rows are its axes
      const double on_geom2 = c.frame[j] * f6[0] + c.frame[3 + j] * f6[1] + c.frame[6 + j] * f6[2];
      total[j] += s2 == 1 ? on_geom2 : -on_geom2;
    }
  }
  return std::sqrt(total[0] * total[0] + total[1] * total[1] + total[2] * total[2]);
}

// J Shape (3, nv) of the point p for hinge joints: column j = axis_j x (p - anchor_j), zero
// off the chain, from the kinematics mj_step1 left. The batch stepper's formula (steppers.py)
// term for term, so both loops see the same J bit for bit; mj_jacSite agrees to rounding.
void translational_jacobian(const CmpGroup& g, const mjData* d, const double* p, double* J) {
  const int nv = g.model->nv;
  for (int j = 0; j < nv; ++j) {
    if (!g.on_chain[j]) {
      J[j] = J[nv + j] = J[2 * nv + j] = 0.0;
      continue;
    }
    const double* a = d->xaxis + 3 * j;
    const double* anchor = d->xanchor + 3 * j;
    const double r[3] = {p[0] - anchor[0], p[1] - anchor[1], p[2] - anchor[2]};
    J[j] = a[1] * r[2] - a[2] * r[1];
    J[nv + j] = a[2] * r[0] - a[0] * r[2];
    J[2 * nv + j] = a[0] * r[1] - a[1] * r[0];
  }
}

// MuJoCo found the simulation unstable (it then resets it silently): steppers.py's _BAD.
bool bad_state(const mjData* d) {
  return d->warning[mjWARN_BADQACC].number + d->warning[mjWARN_BADQVEL].number +
             d->warning[mjWARN_BADQPOS].number >
         0;
}

// One simulation b, reset to its start posture, for all L steps.
void run_simulation(const CmpGroup& g, int b) {
  const mjModel* m = g.model;
  mjData* d = g.datas[b];
  const int M = g.n_joints, N = g.n_basis, nv = m->nv;
  const double* q0 = g.q0_rad + b * nv;
  mj_resetDataKeyframe(m, d, g.key_home);
  std::memcpy(d->qpos, q0, sizeof(double) * nv);
  mj_forward(m, d);
  for (int w = 0; w < mjNWARNING; ++w) d->warning[w].number = 0;  // failures count from here

  std::vector<double> J(3 * nv), tau_f(M), tau(M), eps(M), tau_0(nv);
  double* Wb = g.W + static_cast<size_t>(b) * M * N;
  const double* limit_w = g.limit_w_nm + b * M;
  const double* p_d = g.p_d_m[b];
  const double* p_dot_d = g.p_dot_d_m_s[b];
  const double* p_ddot_d = g.p_ddot_d_m_s2[b];
  double p_dot_prev[3] = {0.0, 0.0, 0.0};
  bool free_of_contact = true;
  bool failed = false;
  const bool nullspace = g.kn_nms_per_rad != 0.0 || g.kq_nm_per_rad != 0.0;

  for (int k = 0; k < g.n_steps; ++k) {
    const size_t bk = static_cast<size_t>(b) * g.n_steps + k;  // records: (B, L, ...)
    // Positions and velocities at the state of step k (mj_step's first half): q, q_dot, p, J.
    mj_step1(m, d);
    const double* q = d->qpos;
    const double* q_dot = d->qvel;
    const double* p = d->site_xpos + 3 * g.site_ee;
    translational_jacobian(g, d, p, J.data());
    double p_dot[3], e[3], e_dot[3], force[3], signal[3];
    for (int i = 0; i < 3; ++i) {
      double s = 0.0;
      for (int j = 0; j < nv; ++j) s += J[i * nv + j] * q_dot[j];
      p_dot[i] = s;
      e[i] = p_d[3 * k + i] - p[i];
      e_dot[i] = p_dot_d[3 * k + i] - p_dot[i];
    }
    cmp::task_forces(e, e_dot, g.kp_n_per_m, g.kd_ns_per_m, g.alpha_t, g.beta_t, force, signal);
    if (g.ki != 0.0) {  // the acceleration of step k is not known before its torque
      for (int i = 0; i < 3; ++i) {
        const double e_ddot = p_ddot_d[3 * k + i] - (p_dot[i] - p_dot_prev[i]) / g.dt_s;
        force[i] = force[i] + g.ki * e_ddot;
        p_dot_prev[i] = p_dot[i];
      }
    }
    const double* psi = g.psi_n[b] + static_cast<size_t>(k) * N;
    for (int j = 0; j < M; ++j) {  // eq. 8 with w(k), then J^T f of both forces
      tau_f[j] = cmp::tp_torque(Wb + j * N, psi, N);
      tau[j] = cmp::jt(J.data(), nv, j, force) + tau_f[j];
      eps[j] = cmp::jt(J.data(), nv, j, signal);
    }
    if (nullspace) {  // N tau_0 = tau_0 - J^T (J J^T + d I)^-1 J tau_0 (impedance.py)
      for (int j = 0; j < nv; ++j) {
        tau_0[j] = -g.kn_nms_per_rad * q_dot[j];
        if (g.kq_nm_per_rad != 0.0) tau_0[j] = tau_0[j] + g.kq_nm_per_rad * (q0[j] - q[j]);
      }
      double A[3][3], rhs[3], y[3];
      cmp::damped_gram(J.data(), nv, tau_0.data(), g.pinv_damping_m2, A, rhs);
      cmp::solve3(A, rhs, y);
      for (int j = 0; j < nv; ++j) tau[j] = tau[j] + (tau_0[j] - cmp::jt(J.data(), nv, j, y));
    }
    std::memcpy(g.p_rec_m + 3 * bk, p, sizeof(double) * 3);
    std::memcpy(g.q_rec_rad + bk * nv, q, sizeof(double) * nv);
    double* tau_applied = g.tau_rec_nm + bk * M;
    for (int j = 0; j < M; ++j) tau_applied[j] = cmp::clip(tau[j], g.tau_max_nm[j]);
    // The motors clamp ctrl to +-tau_max (ctrlrange, checked by the engine): the unclipped
    // command goes in, as in the numpy path. MuJoCo zeroes a non-finite ctrl (mjWARN_BADCTRL).
    std::memcpy(d->ctrl, tau.data(), sizeof(double) * M);
    mj_step2(m, d);
    // A bad state resets the MjData and counts a warning, but a later reset can zero the
    // counters again (measured on MuJoCo 4.1): the failure is remembered at its step.
    failed = failed || bad_state(d);
    if (g.touches) {  // mj_step2 leaves the contacts and constraint forces of this step
      const double f = contact_force_n(g, d);
      g.force_rec_n[bk] = f;
      if (g.learning && !g.learn_in_contact) {  // the opt-in: no learning after contact
        free_of_contact = free_of_contact && f == 0.0;
        const double keep = free_of_contact ? 1.0 : 0.0;
        for (int j = 0; j < M; ++j) eps[j] = eps[j] * keep;
      }
    }
    if (!g.learning) continue;
    const double* gain = g.step_gain[b] + static_cast<size_t>(k) * N;
    // eq. 10: w(k+1) = w(k) + psi P(k+1) eps(k), with the anti-windup
    cmp::update_weights(Wb, M, N, eps.data(), tau.data(), g.tau_max_nm, gain, g.anti_windup != 0,
                        limit_w);
  }
  g.failed[b] = failed ? 1 : 0;
}

// Hands out whole simulations until none is left: a thread that drew cheap ones takes more
// (the reaches differ in cost: friction-loss constraints), so no thread idles at the end.
void run_from_queue(const CmpGroup* g, std::atomic<int>* next) {
  for (int b = (*next)++; b < g->nsim; b = (*next)++) run_simulation(*g, b);
}

}  // namespace

extern "C" {

// Size of the struct, so the loader can check that its mirror matches.
int cmp_group_size() { return static_cast<int>(sizeof(CmpGroup)); }

// MuJoCo's version this was compiled against (mjVERSION_HEADER).
int cmp_mujoco_version() { return mjVERSION_HEADER; }

// Runs the group: simulations shared among nthread threads (the caller's included).
void cmp_run_group(const CmpGroup* g) {
  const int nthread = g->nthread < 1 ? 1 : (g->nthread > g->nsim ? g->nsim : g->nthread);
  std::atomic<int> next{0};
  std::vector<std::thread> workers;
  for (int t = 1; t < nthread; ++t) workers.emplace_back(run_from_queue, g, &next);
  run_from_queue(g, &next);
  for (auto& w : workers) w.join();
}

}  // extern "C"
