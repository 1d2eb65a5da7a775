"""One arithmetic for the scalar cores and the batched engine: the equations are written once,
on "numbers" that are either Python floats (one run: the nodes, `LockstepLoop`) or float64
arrays of shape (N,) (one lane per run: `vr_uav_control.batch`).

Only IEEE-exact operations (+, -, *, /, sqrt, comparisons) and libm functions appear in the
shared equations, always in the same order, so lane i of a batch is bit-identical to the
scalar run i. Matrix products are written out as sums (a BLAS call may fuse or reorder them),
and every transcendental goes through an `Ops` table: `SCALAR` uses `math`, `LANES` numpy's
ufuncs, which give libm's bits for float64 on this project's machines (tested in
test/test_batch.py; a numpy build that vectorizes sin/cos differently would show there first).
"""
from collections.abc import Callable
from dataclasses import dataclass
import math

import numpy as np


@dataclass(frozen=True)
class Ops:
    """The elementwise functions the shared equations call."""

    sin: Callable
    cos: Callable
    tan: Callable
    sqrt: Callable
    atan2: Callable
    asin: Callable
    minimum: Callable   # minimum(a, b), elementwise
    maximum: Callable   # maximum(a, b), elementwise
    select: Callable    # select(condition, if_true, if_false), elementwise
    sign: Callable      # -1, 0 or 1 (NaN: 0 for floats, NaN for lanes; both then fail safe)


def _select(condition, if_true, if_false):
    return if_true if condition else if_false


def _sign(value):
    return (value > 0.0) - (value < 0.0)


SCALAR = Ops(math.sin, math.cos, math.tan, math.sqrt, math.atan2, math.asin, min, max, _select,
             _sign)
LANES = Ops(np.sin, np.cos, np.tan, np.sqrt, np.arctan2, np.arcsin, np.minimum, np.maximum,
            np.where, np.sign)


def clamp(ops, value, low, high):
    """max(low, min(high, value)) (the order the scalar cores always used)."""
    return ops.maximum(low, ops.minimum(high, value))


def matvec3(m, v):
    """(m v) for m a 9-sequence (row-major 3 x 3) and v a 3-sequence: three written-out sums."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    x, y, z = v
    return (m00 * x + m01 * y + m02 * z, m10 * x + m11 * y + m12 * z,
            m20 * x + m21 * y + m22 * z)


def matvec3_transposed(m, v):
    """(m^T v) for m a 9-sequence (row-major 3 x 3)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    x, y, z = v
    return (m00 * x + m10 * y + m20 * z, m01 * x + m11 * y + m21 * z,
            m02 * x + m12 * y + m22 * z)


def dot(a, b):
    """sum a_i b_i, summed left to right (what a BLAS dot may reorder)."""
    total = 0.0
    for x, y in zip(a, b, strict=True):
        total = total + x * y
    return total


def norm(values, ops=SCALAR):
    """sqrt(sum v_i^2), summed left to right."""
    return ops.sqrt(dot(values, values))


def rotation_values(quaternion_wxyz):
    """R_B^E of a unit quaternion [w, x, y, z] as 9 numbers, row-major."""
    qw, qx, qy, qz = quaternion_wxyz
    return (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy),
            2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx),
            2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy))


def rigid_body_rates(x, force_world_n, torque_body_nm, mass_kg, inertia_kg_m2, gravity_mps2):
    """The 13 rigid-body rates of x = (p, v world; q wxyz; w body): v, F/m - g e_z (Eq. 8),
    q_dot = q (x) (0, w) / 2, and J w_dot = tau - w x J w with J = diag(Jxx, Jyy, Jzz) (Eq. 13)."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x[:13]
    fx, fy, fz = force_world_n
    tx, ty, tz = torque_body_nm
    jx, jy, jz = inertia_kg_m2
    return [
        vx, vy, vz,
        fx / mass_kg, fy / mass_kg, fz / mass_kg - gravity_mps2,
        0.5 * (-qx * wx - qy * wy - qz * wz), 0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx), 0.5 * (qw * wz + qx * wy - qy * wx),
        (tx - (jz - jy) * wy * wz) / jx,                                        # Eq. 13
        (ty - (jx - jz) * wz * wx) / jy,
        (tz - (jy - jx) * wx * wy) / jz,
    ]


def quaternion_product(left_wxyz, right_wxyz):
    """Hamilton product left (x) right, 4 numbers each."""
    aw, ax, ay, az = left_wxyz
    bw, bx, by, bz = right_wxyz
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)
