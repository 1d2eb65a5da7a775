"""Issue 21: a rotor fault in the truth, its detection from actuator_state, the allocation on
the remaining rotors; scalar (offline) and batched runs identical."""
import copy
import math

import numpy as np
import pytest

from vr_uav_control.allocator import Allocator
from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import batch_metrics
from vr_uav_control.errors import ControlError
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.offline import resolve_parameters, run_arguments
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.errors import SimError
from vr_uav_sim.faults import RotorFault
from vr_uav_sim.vehicle import VehicleParams

DURATION_S = 3.0
FAULT_S = 2.0


def _merged(scenario, plant=None, allocator=None, **options):
    merged = resolve_parameters(run_arguments(scenario, '/unused', **options))
    merged.setdefault('/**', {})['duration_s'] = DURATION_S
    merged.setdefault('/**/plant', {}).update(plant or {})
    merged.setdefault('/**/allocator', {}).update(allocator or {})
    return merged


RUNS = {
    'arcfc_rotor2': _merged('paper_6_3', {'faults.rotor': 2, 'faults.at_s': FAULT_S},
                            controller='arcfc'),
    'realistic_rotor3': _merged('paper_6_3_realistic', {'faults.rotor': 3,
                                                        'faults.at_s': FAULT_S},
                                controller='arcfc'),
    'physical_rotor1': _merged('paper_6_3_physical', {'faults.rotor': 1,
                                                      'faults.at_s': FAULT_S},
                               controller='arcfc'),
    'half_rotor4': _merged('paper_6_3', {'faults.rotor': 4, 'faults.at_s': FAULT_S,
                                         'faults.thrust_fraction': 0.5}, controller='smc'),
    'annunciated_4': _merged('paper_6_3', allocator={'failed_rotors': [4]}, controller='cfc'),
    'annunciated_pair': _merged('paper_6_3', allocator={'failed_rotors': [1, 2]},
                                controller='arcfc'),
    'quav_rotor2': _merged('paper_6_2', {'faults.rotor': 2, 'faults.at_s': FAULT_S},
                           vehicle='quav'),
    'realistic_none': _merged('paper_6_3_realistic', controller='smc'),
    'p62_none': _merged('paper_6_2'),
}


def _scalar(merged):
    loop = LockstepLoop(copy.deepcopy(merged), DEFAULT_NAMESPACE)
    ticks = list(loop.ticks())
    return loop, np.array([t.odometry.position_m for t in ticks]), np.array(
        [t.allocation.thrust_n for t in ticks])


@pytest.fixture(scope='module')
def batched():
    batch = BatchLoop([copy.deepcopy(m) for m in RUNS.values()], DEFAULT_NAMESPACE)
    records = batch.run()
    return batch, records, batch_metrics(batch, records, DEFAULT_NAMESPACE)


@pytest.mark.parametrize('index', range(len(RUNS)), ids=list(RUNS))
def test_lane_equals_scalar_run_with_faults(batched, index):
    batch, records, _ = batched
    loop, position, thrust = _scalar(list(RUNS.values())[index])
    assert np.max(np.abs(records[index].position_m - position)) <= 1e-9
    assert np.max(np.abs(records[index].thrust_n - thrust)) <= 1e-9
    assert batch.allocators[index].detected == loop.allocator.detected


def test_detection_latency_and_no_false_alarm(batched):
    batch, _, metrics = batched
    names = list(RUNS)
    for name, allocator, m in zip(names, batch.allocators, metrics, strict=True):
        fault = RUNS[name]['/**/plant'].get('faults.rotor', 0)
        if fault and RUNS[name]['/**/plant'].get('faults.thrust_fraction', 0.0) == 0.0:
            (t_s, rotor), = allocator.detected
            assert rotor == fault and FAULT_S < t_s <= FAULT_S + 0.25
            assert m['rotor_fault_s'] == FAULT_S
            assert m['rotor_fault_detected_s'] == pytest.approx(t_s)
        else:   # no fault, half thrust left (above the 0.5 share), or annunciated
            assert allocator.detected == []
            if not fault:
                assert m['rotor_fault_s'] is None and m['rotor_fault_detected_s'] is None
    # Total loss at 2.0 s, flown on 3 rotors: still within centimetres 1 s later (paper_6_3's
    # s_m,u is above nominal over 2-3 s; where it falls far below, three rotors are lost:
    # notes, "Results").
    assert max(metrics[0]['max_position_error_after_fault_m']) < 0.05


def test_fault_refuses_bad_input():
    for bad in ({'rotor': 5}, {'rotor': -1}, {'thrust_fraction': 1.5},
                {'thrust_fraction': -0.1}, {'at_s': -1.0}, {'rotor': 1.5}, {'rotor': 'two'},
                {'thrust_fraction': float('nan')}, {'at_s': float('inf')}):
        with pytest.raises(SimError, match='faults'):
            RotorFault(**bad)
    assert RotorFault(2, 1.0).factors(0.999) == [1.0] * 4
    assert RotorFault(2, 1.0, 0.25).factors(1.0) == [1.0, 0.25, 1.0, 1.0]


def _allocator():
    return Allocator(VehicleParams(), ActuatorParams(thrust_min_n=0.0, thrust_max_n=40.0,
                                                     tilt_max_rad=math.radians(60.0)))


def test_failed_rotors_refused_and_rank():
    allocator = _allocator()
    for bad in ([0], [5], [2, 2]):
        with pytest.raises(ControlError, match='failed_rotors'):
            allocator.set_failed_rotors(bad)
    weight = VehicleParams().mass_kg * VehicleParams().gravity_mps2
    for rotor in range(1, 5):   # one out: rank 6, level hover exact within the limits
        allocator.set_failed_rotors([rotor])
        assert allocator.lost_axes == ()
        hover = allocator.allocate(np.array([0.0, 0.0, weight]), np.zeros(3))
        assert hover.thrust_n[rotor - 1] == 0.0 and hover.status == 'exact'
        assert np.max(np.abs(hover.unallocated)) < 1e-9
        assert 18.0 < max(hover.thrust_n) < 28.0
    allocator.set_failed_rotors([1, 2])   # a diagonal pair: rank 5, an axis given up
    assert 'rank 5' in allocator.capability and len(allocator.lost_axes) == 1
    allocator.set_failed_rotors([1, 3])   # another pair: rank 6 but over the ceiling
    assert 'rank 6' in allocator.capability and 'cannot hover' in allocator.capability
    best = allocator.allocate(np.array([0.0, 0.0, weight]), np.zeros(3))
    assert best.thrust_n[0] == best.thrust_n[2] == 0.0 and max(best.thrust_n) <= 40.0
    assert np.max(np.abs(best.unallocated[3:])) < 1.0   # torques first (priority)
    allocator.set_failed_rotors([])
    assert allocator.capability == 'all four rotors'


def test_hold_margin_with_three_rotors():
    allocator = _allocator()
    weight = VehicleParams().mass_kg * VehicleParams().gravity_mps2
    level = np.array([0.0, 0.0, weight])
    healthy = allocator.hold_margin(level)
    allocator.set_failed_rotors([1])
    three = allocator.hold_margin(level)
    assert three == pytest.approx((60.0 - 35.26) / 60.0, abs=0.01) and three < healthy
    pitch = math.radians(-25.0)  # R^T [0, 0, m g] at pitch -25 deg: beyond 60 deg tilts
    assert allocator.hold_margin(weight * np.array([-math.sin(pitch), 0.0, math.cos(
        pitch)])) == pytest.approx(-0.069, abs=0.002)


def test_a_quav_with_a_rotor_out_says_it_gives_up_an_axis():
    quav = Allocator(VehicleParams(), ActuatorParams(thrust_max_n=40.0), 'quav')
    quav.set_failed_rotors([2])
    assert 'rank 3 of 4' in quav.capability and len(quav.lost_axes) == 1
    weight = VehicleParams().mass_kg * VehicleParams().gravity_mps2
    hover = quav.allocate(np.array([0.0, 0.0, weight]), np.zeros(3))
    assert hover.thrust_n[1] == 0.0
