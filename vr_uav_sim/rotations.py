"""Quaternion helpers for the plant. Quaternions are [w, x, y, z], body -> world."""
import numpy as np

from vr_uav_sim.lanes import quaternion_product


def rotation_from_quaternion(quaternion_wxyz):
    """R_B^E (3, 3) of a unit quaternion [w, x, y, z].

    Built from one flat tuple: numpy's nested-sequence parsing costs more than the math.
    Pass a list of floats in hot loops (numpy scalars make the arithmetic slower).
    """
    qw, qx, qy, qz = quaternion_wxyz
    return np.array((
        1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy),
        2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx),
        2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy),
    )).reshape(3, 3)


def quaternion_multiply(left_wxyz, right_wxyz):
    """Hamilton product left (x) right."""
    return np.array(quaternion_product(left_wxyz, right_wxyz))
