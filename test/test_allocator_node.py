"""The allocator node at its limits: in realtime, a wrench_cmd every 4 ms (250 Hz) that no
allocation can meet is answered on every tick, in order, within the limits, and the per-rotor
saturation is on /diagnostics; an offline run whose solves fail carries the solver's WARN and
counts them in metrics.json."""
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import numpy as np
from sensor_msgs.msg import JointState
from test_allocator_limits import FailingModel
from test_bad_input import WEIGHT_N, Listener, start, statuses, stop
from test_nodes import spin_for, spin_until

from vr_uav_control import offline
from vr_uav_control.allocator import SATURATION_TOLERANCE, Allocator
from vr_uav_control.flight_log import load_flight
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.ros_node import LOCKSTEP_QOS

TICKS = 250                 # one second at 250 Hz
PERIOD_S = 0.004
TILT_MAX_DEG = 60.0         # config/vr_uav.yaml actuators.tilt_max_deg


def _saturating(index):
    """A lateral force asking 62-70 deg of tilt plus a roll torque: never reachable."""
    angle = math.radians(62.0 + 8.0 * index / TICKS)
    return (np.array([WEIGHT_N * math.tan(angle), 0.0, WEIGHT_N]),
            np.array([3.0 * math.sin(index / 10.0), 0.0, 0.0]))


def test_realtime_allocator_answers_every_saturated_tick_at_250_hz(probe):
    node, executor = probe
    process = start('allocator_node', '-p', 'mode:=realtime')
    commands = Listener(node, JointState, topics.ACTUATOR_CMD, LOCKSTEP_QOS)
    # actuator_cmd's second lockstep reader (the setpoint's place): the output gate waits for it
    Listener(node, JointState, topics.ACTUATOR_CMD, LOCKSTEP_QOS)
    refused = Listener(node, WrenchStamped, topics.UNALLOCATED, LOCKSTEP_QOS)
    diagnostics = Listener(node, DiagnosticArray, topics.DIAGNOSTICS,
                           topics.qos_for(topics.DIAGNOSTICS))
    wrench_pub = node.create_publisher(WrenchStamped, topics.WRENCH_CMD, LOCKSTEP_QOS)
    try:
        spin_until(executor, lambda: wrench_pub.get_subscription_count() > 0)
        for index in range(TICKS):
            force, torque = _saturating(index)
            wrench_pub.publish(conv.wrench_to_msg(index * 4_000_000, force, torque,
                                                  topics.BODY_FRAME))
            spin_for(executor, PERIOD_S)     # the 250 Hz pace of the wrench_cmd writer
        spin_until(executor, lambda: len(refused.messages) >= TICKS)
    finally:
        stop(process)
    decoded = [conv.actuators_from_msg(msg) for msg in commands.messages]
    assert [stamp for stamp, *_ in decoded] == [index * 4_000_000 for index in range(TICKS)]
    for _, thrust, alpha, beta, _ in decoded:
        assert np.all(np.abs(np.degrees(alpha)) <= TILT_MAX_DEG + 1e-9)
        assert np.all(np.abs(np.degrees(beta)) <= TILT_MAX_DEG + 1e-9)
        assert np.all(thrust <= 40.0)
    shortfall = [conv.wrench_from_msg(msg) for msg in refused.messages]
    assert all(np.max(np.abs(np.concatenate(parts[1:]))) > SATURATION_TOLERANCE
               for parts in shortfall)
    saturation = statuses(diagnostics, conv.ALLOCATOR_SATURATION_STATUS_NAME)
    assert saturation and all(s.level == DiagnosticStatus.OK for s in saturation)
    assert 'alpha' in saturation[0].message
    assert {pair.key for pair in saturation[0].values} == {f'rotor_{i}' for i in range(1, 5)}
    assert not statuses(diagnostics, conv.ALLOCATOR_SOLVER_STATUS_NAME)


def test_failed_solves_are_warned_in_the_bag_and_counted_in_metrics(tmp_path, monkeypatch):
    """SMC at wind 3 saturates within 5 s (test_batch); every limited solve fails here."""
    built = Allocator.__init__

    def failing(self, *args, **kwargs):
        built(self, *args, **kwargs)
        self.qp._model = FailingModel(self.qp._model)
    monkeypatch.setattr(Allocator, '__init__', failing)
    merged = offline.resolve_parameters(offline.run_arguments(
        'paper_6_3', '/unused', controller='smc', wind_scale=3.0, seed=4))
    merged.setdefault('/**', {})['duration_s'] = 5.0
    metrics = offline.run(merged, tmp_path)
    assert metrics['saturated_fraction'] > 0.0
    assert metrics['allocator_fallbacks'] > 0
    log = load_flight(tmp_path / 'bag')
    assert log.allocator_fallbacks == metrics['allocator_fallbacks']
    assert log.counts[topics.DIAGNOSTICS] == metrics['allocator_fallbacks']
