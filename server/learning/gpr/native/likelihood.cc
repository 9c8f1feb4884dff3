// The shared GPR log marginal likelihood and its gradient (server/learning/gpr/hyper.py,
// SharedLikelihood), compiled: one call per L-BFGS-B evaluation, with the GIL released for
// all of it (ctypes' CDLL), so a fit's starts overlap on threads at any size.
//
// All P normalised outputs share one kernel k(c, c') = s^2 exp(-|(c - c') / l|^2 / 2) + n^2 d
// (Rasmussen & Williams eq. 2.30, 5.9; the paper's eq. 16 is its posterior mean):
//
//     log p(Y) = -tr(Y^T K^-1 Y) / 2 - P log|K| / 2 - n P log(2 pi) / 2
//     d/dtheta = tr((A A^T - P K^-1) dK/dtheta) / 2,      A = K^-1 Y
//
// A A^T = K^-1 S K^-1 with S = Y Y^T. Two ways to form it, and the caller's S picks:
// - from S (given once per fit), two symmetric (n, n) products: 4 n^3, as SharedLikelihood;
// - from Y, A = K^-1 Y by one symmetric product and A A^T by one rank-P update: 3 n^2 P.
// The caller passes S where 4 n < 3 P, the fewer flops (n below 138 at P = 184; measured on
// an AVX-512 host, the Y form alone ran 0.89-0.92x numpy's at n = 50-100). The kernel and the
// gradient sums run over the lower triangle only: the same quantities, summed in another
// order, so they agree with numpy to rounding, not bit for bit.
//
// No BLAS is linked: the caller passes scipy's own (its cython_blas / cython_lapack C
// pointers), so both paths run the same OpenBLAS under the same thread limits.

#include <cmath>
#include <cstddef>
#include <vector>

namespace {

using Potrf = void (*)(const char*, const int*, double*, const int*, int*);
using Symm = void (*)(const char*, const char*, const int*, const int*, const double*,
                      const double*, const int*, const double*, const int*, const double*,
                      double*, const int*);
using Syrk = void (*)(const char*, const char*, const int*, const int*, const double*,
                      const double*, const int*, const double*, double*, const int*);

constexpr double kLog2Pi = 1.8378770664093454835606594728112;  // log(2 pi)

}  // namespace

extern "C" {

// Mirrored field by field by GprBlas in server/learning/gpr/native/__init__.py.
struct CmpGprBlas {
  Potrf dpotrf;
  Potrf dpotri;  // the same signature: (uplo, n, a, lda, info)
  Symm dsymm;
  Syrk dsyrk;
};

int cmp_gpr_blas_size() { return static_cast<int>(sizeof(CmpGprBlas)); }

// log p(Y | X, theta) into *lml and d/dtheta into gradient (dims + 2 values), for
//   squared  (dims, n, n): the squared distance along each query dimension (symmetric),
//   y        (n, P) column-major: the normalised outputs,
//   s        (n, n): S = Y Y^T, both triangles, or nullptr to form A A^T from y,
//   theta    (dims + 2): log s^2, log l_1 .. log l_dims, log n^2.
// Returns 0, or LAPACK's info (> 0) where K is not positive definite; then nothing is written.
int cmp_gpr_log_likelihood(const CmpGprBlas* blas, int n, int dims, int P,
                           const double* squared, const double* y, const double* s,
                           const double* theta,
                           double jitter, double* lml, double* gradient) {
  const std::size_t nn = static_cast<std::size_t>(n) * n;
  // Per thread, reused: a fit's starts call this from their own threads, thousands of times.
  thread_local std::vector<double> work;
  const std::size_t nP = static_cast<std::size_t>(n) * P;
  const std::size_t product = s != nullptr ? nn : nP;
  work.resize(3 * nn + product + dims);
  double* k_rbf = work.data();      // s^2 exp(...), lower triangle
  double* k_mat = k_rbf + nn;       // K, then L, then K^-1 (lower triangles)
  double* outer = k_mat + nn;       // A A^T (the lower triangle is read)
  double* a = outer + nn;           // A = K^-1 Y (n, P), or K^-1 S (n, n); column-major
  double* inverse_l2 = a + product;

  const double amplitude = std::exp(theta[0]);
  const double noise = std::exp(theta[dims + 1]);
  for (int k = 0; k < dims; ++k) inverse_l2[k] = std::exp(-2.0 * theta[1 + k]);

  // Column-major (i, j) sits at i + j n; every (n, n) array here is symmetric in value, so
  // the lower triangle i >= j is all that is read or written.
  for (int j = 0; j < n; ++j) {
    for (int i = j; i < n; ++i) {
      const std::size_t at = i + static_cast<std::size_t>(j) * n;
      double r2 = 0.0;
      for (int k = 0; k < dims; ++k) r2 += inverse_l2[k] * squared[k * nn + at];
      const double value = amplitude * std::exp(-0.5 * r2);
      k_rbf[at] = value;
      k_mat[at] = i == j ? value + (noise + jitter) : value;
    }
  }

  const char lower = 'L', left = 'L', no_trans = 'N';
  int info = 0;
  blas->dpotrf(&lower, &n, k_mat, &n, &info);
  if (info != 0) return info;
  double half_log_det = 0.0;
  for (int i = 0; i < n; ++i) half_log_det += std::log(k_mat[i + static_cast<std::size_t>(i) * n]);
  blas->dpotri(&lower, &n, k_mat, &n, &info);
  if (info != 0) return info;

  const double one = 1.0, zero = 0.0;
  double data = 0.0;  // tr(Y^T K^-1 Y) = tr(K^-1 S)
  if (s != nullptr) {
    const char right = 'R';
    blas->dsymm(&left, &lower, &n, &n, &one, k_mat, &n, s, &n, &zero, a, &n);
    blas->dsymm(&right, &lower, &n, &n, &one, k_mat, &n, a, &n, &zero, outer, &n);
    for (int i = 0; i < n; ++i) data += a[i + static_cast<std::size_t>(i) * n];
  } else {
    blas->dsymm(&left, &lower, &n, &P, &one, k_mat, &n, y, &n, &zero, a, &n);
    blas->dsyrk(&lower, &no_trans, &n, &P, &one, a, &n, &zero, outer, &n);
    for (std::size_t at = 0; at < nP; ++at) data += a[at] * y[at];
  }

  // dK/dlog s^2 = K_rbf, dK/dlog l_k = K_rbf (c_k - c'_k)^2 / l_k^2, dK/dlog n^2 = n^2 I
  double d_amplitude = 0.0, trace = 0.0;
  for (int k = 0; k < dims; ++k) gradient[1 + k] = 0.0;
  for (int j = 0; j < n; ++j) {
    for (int i = j; i < n; ++i) {
      const std::size_t at = i + static_cast<std::size_t>(j) * n;
      const double inner = outer[at] - P * k_mat[at];
      if (i == j) trace += inner;
      const double weighted = (i == j ? 1.0 : 2.0) * inner * k_rbf[at];
      d_amplitude += weighted;
      for (int k = 0; k < dims; ++k) gradient[1 + k] += weighted * squared[k * nn + at];
    }
  }
  gradient[0] = 0.5 * d_amplitude;
  for (int k = 0; k < dims; ++k) gradient[1 + k] *= 0.5 * inverse_l2[k];
  gradient[dims + 1] = 0.5 * noise * trace;
  *lml = -0.5 * data - P * half_log_det - 0.5 * n * P * kLog2Pi;
  return 0;
}

}  // extern "C"
