"""Euler-angle kinematics of the control-oriented model (Eqs. 3-4) and quaternion conversions.

w = [phi, theta, psi] (roll, pitch, yaw), R_B^E = Rz(psi) Ry(theta) Rx(phi) (Eq. 3),
omega_B = T(w) w_dot (Eq. 4). Quaternions are [w, x, y, z], body -> world.
"""
import math

import numpy as np

from vr_uav_sim.lanes import SCALAR, clamp, matvec3, rotation_values


def rotation_from_euler(euler_rad):
    """R_B^E (3, 3) for w = [phi, theta, psi] (Eq. 3)."""
    phi, theta, psi = euler_rad
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def euler_rate_matrix(euler_rad):
    """T(w) (3, 3) with omega_B = T w_dot (Eq. 4); det T = cos(theta)."""
    phi, theta, _ = euler_rad
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]])


def euler_rate_matrix_inverse(euler_rad):
    """T(w)^-1 (3, 3): w_dot = T^-1 omega_B (closed form; singular at cos(theta) = 0)."""
    phi, theta, _ = euler_rad
    sf, cf = math.sin(phi), math.cos(phi)
    sec = 1.0 / math.cos(theta)
    tt = math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf * sec, cf * sec]])


def euler_rate_matrix_dot(euler_rad, euler_rate_radps):
    """dT/dt (3, 3) along w_dot (time derivative of Eq. 4's T)."""
    phi, theta, _ = euler_rad
    phi_dot, theta_dot, _ = euler_rate_radps
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return np.array([
        [0.0, 0.0, -ct * theta_dot],
        [0.0, -sf * phi_dot, cf * ct * phi_dot - sf * st * theta_dot],
        [0.0, -cf * phi_dot, -sf * ct * phi_dot - cf * st * theta_dot],
    ])


def quaternion_from_euler(euler_rad):
    """Unit quaternion [w, x, y, z] of R = Rz(psi) Ry(theta) Rx(phi)."""
    return np.array(quaternion_values(np.asarray(euler_rad, dtype=float).tolist()))


def quaternion_values(euler_rad):
    """`quaternion_from_euler` as 4 floats, from 3 floats [phi, theta, psi] (rad).

    Python floats, not numpy scalars: scalar arithmetic on numpy float64 costs several times
    more, and this runs every control tick.
    """
    phi, theta, psi = euler_rad
    half_phi, half_theta, half_psi = 0.5 * phi, 0.5 * theta, 0.5 * psi
    cr, sr = math.cos(half_phi), math.sin(half_phi)
    cp, sp = math.cos(half_theta), math.sin(half_theta)
    cy, sy = math.cos(half_psi), math.sin(half_psi)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def euler_from_quaternion(quaternion_wxyz):
    """[phi, theta, psi] (rad) of a unit quaternion [w, x, y, z] (ZYX, |theta| <= pi/2)."""
    return np.array(euler_values(np.asarray(quaternion_wxyz, dtype=float).tolist()))


def euler_values(quaternion_wxyz):
    """`euler_from_quaternion` as 3 floats (rad), from 4 floats [w, x, y, z] (see
    `quaternion_values` for why floats)."""
    return euler_lanes(SCALAR, quaternion_wxyz)


def euler_lanes(ops, quaternion_wxyz):
    """[phi, theta, psi] (rad) of a unit quaternion [w, x, y, z], on numbers (floats or
    lanes, vr_uav_sim.lanes)."""
    qw, qx, qy, qz = quaternion_wxyz
    roll = ops.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = ops.asin(clamp(ops, 2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = ops.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def wrap_angle(angle_rad):
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % (2.0 * math.pi) - math.pi


def wrap_angle_value(angle_rad):
    """One float angle (rad) wrapped into [-pi, pi); bit-identical to `wrap_angle`."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def generalized_state(position_m, quaternion_wxyz, velocity_body_mps, omega_body_radps):
    """q = [p, w] and q_dot = [p_dot (world), w_dot] from an odometry sample (Eqs. 2, 4).

    Inputs (3,) m, (4,) [w, x, y, z], (3,) m/s base_link, (3,) rad/s base_link; returns two
    (6,) arrays (m, rad) and (m/s, rad/s). Velocity arrives in base_link (REP 105) and is
    rotated into the world frame.
    """
    q, q_dot = generalized_state_lanes(SCALAR, *(np.asarray(v, dtype=float).tolist() for v in (
        position_m, quaternion_wxyz, velocity_body_mps, omega_body_radps)))
    return np.array(q), np.array(q_dot)


def generalized_state_lanes(ops, position_m, quaternion_wxyz, velocity_body_mps,
                            omega_body_radps):
    """`generalized_state` on numbers (floats or lanes): (q, q_dot), 6 numbers each."""
    euler = euler_lanes(ops, quaternion_wxyz)
    phi, theta, _ = euler
    sf, cf = ops.sin(phi), ops.cos(phi)
    sec, tt = 1.0 / ops.cos(theta), ops.tan(theta)
    wx, wy, wz = omega_body_radps
    velocity_world = matvec3(rotation_values(quaternion_wxyz), velocity_body_mps)   # R v_B
    q_dot = (*velocity_world, wx + (sf * wy + cf * wz) * tt,                       # T^-1 omega
             cf * wy - sf * wz, (sf * wy + cf * wz) * sec)
    return (*position_m, *euler), q_dot
