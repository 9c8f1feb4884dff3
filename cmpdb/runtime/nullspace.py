"""The null-space projection of eq. 7 for one 3 x M Jacobian, on Python floats.

    N tau_0 = tau_0 - J^T (J J^T + d I)^-1 J tau_0,   d = PINV_DAMPING_M2

as server/learning/impedance.py's ``nullspace_project`` (batched, LU per system). The
runtime folds J^T into eq. 7's force, so only y = (J J^T + d I)^-1 J tau_0 is solved here.
"""

from __future__ import annotations

#: Damping of J J^T [m^2]: impedance.PINV_DAMPING_M2, whose module loads MuJoCo with the
#: robot registry (a test keeps them equal).
PINV_DAMPING_M2 = 1e-6


def damped_solve(A: list[list[float]], r: list[float]) -> list[float]:
    """y = (A + d I)^-1 r for the symmetric 3x3 A = J J^T, by its adjugate: a third of
    np.linalg.solve's cost on one 3x3 system here. The damping d keeps the condition number
    below |J|^2 / d; the result matches LU's (the engine's) to 1e-13 N m in the torque of
    eq. 7 at ordinary postures, and to 1e-9 of it at an exact singularity (tests/runtime)."""
    d = PINV_DAMPING_M2
    a00, a01, a02 = A[0][0] + d, A[0][1], A[0][2]
    a11, a12, a22 = A[1][1] + d, A[1][2], A[2][2] + d
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    inv_det = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    r0, r1, r2 = r
    return [
        (c00 * r0 + c01 * r1 + c02 * r2) * inv_det,
        (c01 * r0 + c11 * r1 + c12 * r2) * inv_det,
        (c02 * r0 + c12 * r1 + c22 * r2) * inv_det,
    ]
