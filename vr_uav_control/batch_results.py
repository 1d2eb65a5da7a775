"""What a batched run's record gives without a bag: the FlightLog its bag would give
(`run_flight_log`) and its metrics.json object (`batch_metrics`), for each lane of a
`BatchLoop`.
"""
import json

import numpy as np

from vr_uav_control.batch import BatchLoop, RunRecord
from vr_uav_control.flight_data import FlightLog, Series, pose_rows, reference_rows
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.metrics import compute_metrics, finite_or_none
from vr_uav_msgs_py.params_file import description
from vr_uav_msgs_py.roster import SIMULATED_ROLES

QUATERNION_KEYS = ('qw', 'qx', 'qy', 'qz')


def run_flight_log(loop: LockstepLoop, record: RunRecord, reference, namespace):
    """The FlightLog the run's bag would give (flight_log.load_flight), from its record and
    reference wire rows (ticks, 10): the same rows, descriptions and conversions, no bag."""
    timing = loop.timing
    ticks = len(record.position_m)   # a RunRecord.head: its first ticks only
    stamps = np.arange(ticks, dtype=np.int64) * timing.period_ns
    reference = reference[:ticks]
    odom = {'x': record.position_m[:, 0], 'y': record.position_m[:, 1],
            'z': record.position_m[:, 2],
            **{key: record.quaternion_wxyz[:, i] for i, key in enumerate(QUATERNION_KEYS)}}
    reference_columns = {key: reference[:, i] for i, key in enumerate(
        ('x', 'y', 'z', *QUATERNION_KEYS, 'vx', 'vy', 'vz'))}
    descriptions = {node: json.loads(json.dumps(
        description(node, loop.params[node]), sort_keys=True))['parameters']
        for node in SIMULATED_ROLES}
    return FlightLog('(batched run: no bag)', namespace, descriptions,
                     pose=Series(stamps, pose_rows(odom)),
                     reference=Series(stamps, reference_rows(reference_columns)),
                     thrust_cmd=Series(stamps, record.thrust_n),
                     eta_hat=Series(stamps, record.eta_hat[:, None]),
                     unallocated=Series(stamps, record.unallocated),
                     crash=None if record.crash is None else Series(
                         np.array([record.crash[0] * timing.period_ns], dtype=np.int64),
                         np.array([[record.crash[1], record.crash[2], 0.0]])),
                     allocator_fallbacks=loop.allocator.fallbacks)


def batch_metrics(batch: BatchLoop, records, namespace):
    """The metrics.json object of every run (metrics.compute_metrics on its FlightLog)."""
    return [finite_or_none(compute_metrics(run_flight_log(
        loop, record, batch.reference_rows[:, :, lane], namespace)))
        for lane, (loop, record) in enumerate(zip(batch.loops, records, strict=True))]
