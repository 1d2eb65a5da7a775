"""Run metrics (metrics.json) computed from a FlightLog, i.e. from any bag of this project.

Errors are odom minus reference at equal stamps, over the whole run; attitude errors are
wrapped Euler differences in degrees. See doc/bags.md "metrics.json" for every key. They are of
the graph's own messages only: `skipped_messages` counts, per topic and reason, the foreign or
malformed ones the bag also holds (flight_log).
"""
import math

import numpy as np
from scipy.ndimage import uniform_filter1d

from vr_uav_control.allocator import SATURATION_TOLERANCE
from vr_uav_control.errors import ControlError
from vr_uav_control.flight_data import FlightLog, Series
from vr_uav_control.kinematics import wrap_angle

HF_WINDOW_S = 0.05          # moving-mean window of thrust_hf_rms_n, s
MOTION_EPSILON_MPS = 1e-9   # reference speed below which the position transition has ended


def _matched(a: Series, b: Series):
    """Rows of a and b at the stamps both have."""
    common, ia, ib = np.intersect1d(a.stamp_ns, b.stamp_ns, assume_unique=True,
                                    return_indices=True)
    return common, a.values[ia], b.values[ib]


def tracking_errors(log: FlightLog):
    """(stamps, position error (n, 3) m, attitude error (n, 3) rad, reference rows)."""
    if log.pose is None or log.reference is None:
        raise ControlError(f'bag {log.bag_dir} has no odom or no reference: cannot compute '
                           'tracking errors')
    stamps, pose, reference = _matched(log.pose, log.reference)
    if len(stamps) == 0:
        raise ControlError(f'bag {log.bag_dir}: odom and reference share no stamp')
    position_error = pose[:, :3] - reference[:, :3]
    attitude_error = wrap_angle(pose[:, 3:6] - reference[:, 3:6])
    return stamps, position_error, attitude_error, reference


def horizontal_drift(stamps, position_error, reference):
    """Largest horizontal distance from the reference after the last reference motion."""
    moving = np.linalg.norm(reference[:, 6:9], axis=1) > MOTION_EPSILON_MPS
    start = np.flatnonzero(moving)[-1] + 1 if moving.any() else 0
    if start >= len(stamps):
        return 0.0
    return float(np.max(np.linalg.norm(position_error[start:, :2], axis=1)))


def thrust_smoothness(thrust: Series, rate_hz):
    """(HF RMS (4,) N, total variation per second (4,) N/s) of the commanded thrusts."""
    window = max(1, int(round(HF_WINDOW_S * rate_hz)))
    moving_mean = uniform_filter1d(thrust.values, size=window, axis=0, mode='nearest')
    hf_rms = np.sqrt(np.mean((thrust.values - moving_mean) ** 2, axis=0))
    span_s = max((thrust.stamp_ns[-1] - thrust.stamp_ns[0]) * 1e-9, 1.0 / rate_hz)
    variation = np.sum(np.abs(np.diff(thrust.values, axis=0)), axis=0) / span_s
    return hf_rms, variation


def control_rate_hz(log: FlightLog):
    rate = log.parameter('control_rate_hz')
    if rate is not None:
        return float(rate)
    steps = np.diff(log.pose.stamp_ns)
    return 1e9 / float(np.median(steps))


def compute_metrics(log: FlightLog):
    """The metrics.json object for one run; `skipped_messages` is the log's `skipped`."""
    stamps, position_error, attitude_error, reference = tracking_errors(log)
    rate = control_rate_hz(log)
    attitude_deg = np.degrees(attitude_error)
    metrics = {
        'scenario': log.parameter('scenario', 'unknown'),
        'controller': log.parameter('controller', 'unknown', node='controller'),
        'vehicle': log.parameter('vehicle_kind', 'unknown'),
        'seed': log.parameter('seed'),
        'wind_scale': log.parameter('wind_scale', None, node='wind'),
        'duration_s': round(len(stamps) / rate, 9),
        'control_rate_hz': rate,
        'rms_position_error_m': _rms(position_error),
        'rms_attitude_error_deg': _rms(attitude_deg),
        'max_position_error_m': np.max(np.abs(position_error), axis=0).tolist(),
        'max_attitude_error_deg': np.max(np.abs(attitude_deg), axis=0).tolist(),
        'max_horizontal_drift_m': horizontal_drift(stamps, position_error, reference),
        'skipped_messages': {topic: dict(reasons)
                             for topic, reasons in log.skipped.items()},
    }
    if log.thrust_cmd is not None and len(log.thrust_cmd) > 1:
        hf_rms, variation = thrust_smoothness(log.thrust_cmd, rate)
        metrics['thrust_hf_rms_n'] = hf_rms.tolist()
        metrics['thrust_total_variation_n_per_s'] = variation.tolist()
    else:
        metrics['thrust_hf_rms_n'] = metrics['thrust_total_variation_n_per_s'] = None
    eta = log.eta_hat
    metrics['eta_hat_max'] = None if eta is None else float(np.max(eta.values))
    metrics['eta_hat_final'] = None if eta is None else float(eta.values[-1, 0])
    unallocated = log.unallocated
    metrics['saturated_fraction'] = (None if unallocated is None else float(np.mean(
        np.max(np.abs(unallocated.values), axis=1) > SATURATION_TOLERANCE)))
    crash = log.crash   # the plant's plant/crash message (vr_uav_sim.rotor_physics)
    metrics['crashed'] = crash is not None
    metrics['crash_s'] = None if crash is None else float(crash.values[0, 0])
    metrics['crash_speed_mps'] = None if crash is None else float(crash.values[0, 1])
    metrics['allocator_fallbacks'] = log.allocator_fallbacks
    metrics.update(fault_metrics(log, stamps, position_error, attitude_deg))
    return metrics


def fault_metrics(log: FlightLog, stamps, position_error, attitude_deg):
    """rotor_fault_s (the plant's configured faults.at_s; null without a fault),
    rotor_fault_detected_s (the first tick from then on the allocator commands the failed
    rotor exactly 0 N, i.e. has excluded it; null when it never does) and the max position
    (m) and attitude (deg) errors per axis from the fault on (issue 21)."""
    rotor = int(log.parameter('faults.rotor', 0, node='plant') or 0)
    result = {'rotor_fault': rotor or None, 'rotor_fault_s': None,
              'rotor_fault_detected_s': None, 'max_position_error_after_fault_m': None,
              'max_attitude_error_after_fault_deg': None}
    if not rotor:
        return result
    at_s = float(log.parameter('faults.at_s', 0.0, node='plant'))
    result['rotor_fault_s'] = at_s
    times = np.asarray(stamps, dtype=float) * 1e-9
    after = times >= at_s - 1e-12
    if after.any():
        result['max_position_error_after_fault_m'] = np.max(
            np.abs(position_error[after]), axis=0).tolist()
        result['max_attitude_error_after_fault_deg'] = np.max(
            np.abs(attitude_deg[after]), axis=0).tolist()
    thrust = log.thrust_cmd
    if thrust is not None:
        thrust_s = np.asarray(thrust.stamp_ns, dtype=float) * 1e-9
        excluded = (thrust_s >= at_s - 1e-12) & (thrust.values[:, rotor - 1] == 0.0)
        if excluded.any():
            result['rotor_fault_detected_s'] = float(thrust_s[np.argmax(excluded)])
    return result


def _rms(values):
    return np.sqrt(np.mean(values ** 2, axis=0)).tolist()


def finite_or_none(metrics):
    """JSON has no NaN: replace non-finite floats by None (and say so in doc/bags.md)."""
    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, list):
            return [clean(v) for v in value]
        return value
    return {key: clean(value) for key, value in metrics.items()}
