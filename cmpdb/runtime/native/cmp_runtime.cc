// The C ABI of one cmpdb.runtime step (cmp_step.h's cmp::runtime_step), for ctypes: no MuJoCo,
// no Python headers. Built and loaded by cmpdb/runtime/native/__init__.py, which mirrors
// cmp::RuntimeArgs field by field.

#include "cmp_step.h"

extern "C" {

// Size of the struct, so the loader can check that its mirror matches.
int cmp_runtime_args_size() { return static_cast<int>(sizeof(cmp::RuntimeArgs)); }

// One step; the flags of cmp::RuntimeFlags.
int cmp_runtime_step(cmp::RuntimeArgs* args, const double* row, const double* psi_n,
                     const double* psi, const double* decay, int mode, double max_error_m) {
  return cmp::runtime_step(*args, row, psi_n, psi, decay, mode, max_error_m);
}

}  // extern "C"
