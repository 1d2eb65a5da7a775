"""vr_uav_tune's objective: J of one run from its terms, and the worker that computes the
terms of every lane of a batch on the batched engine, with the early stop.

The objective (doc/campaigns.md "Tuning"): the mean over the training runs of

    J = e_p / 1 cm + e_a / 1 deg + h / 0.5 N + 20 s + 100 f + [stopped] (100 + 100 d)

e_p, e_a: RMS position / attitude error norms; h: thrust HF RMS (mean of the four rotors);
s: saturated fraction of the run's ticks; f: failsafe (hover-hold) fraction; d: the fraction
of ticks after an early stop. A run is stopped (BatchLoop.run's early stop, the tuner only)
when its position error exceeds STOP_POSITION_ERROR_M or it has been saturated on
STOP_SATURATED_FRACTION of its ticks: it counts as diverged.
"""
from dataclasses import dataclass
import math

import numpy as np

from vr_uav_control.batch import BatchLoop
from vr_uav_control.batch_results import run_flight_log
from vr_uav_control.campaign_executors import source_fingerprint
from vr_uav_control.errors import ControlError
from vr_uav_control.metrics import compute_metrics
from vr_uav_msgs_py.topics import DEFAULT_NAMESPACE

DEFINITION = __doc__.split('The objective')[1].split('\n\n')[1].strip()   # the J line
STOP_POSITION_ERROR_M = 1.0     # m, early stop: position error beyond this = diverged
STOP_SATURATED_FRACTION = 0.02  # early stop: saturated on this share of the run's ticks


@dataclass(frozen=True)
class Weights:
    """The objective's scales and penalties (module docstring; doc/campaigns.md "Tuning")."""

    position_m: float = 0.01      # m of RMS position error norm that counts 1
    attitude_deg: float = 1.0     # deg of RMS attitude error norm that counts 1
    thrust_hf_n: float = 0.5      # N of thrust HF RMS that counts 1
    saturated: float = 20.0       # per unit of saturated fraction
    failsafe: float = 100.0       # per unit of failsafe fraction
    stopped: float = 100.0        # once, for a run stopped early (diverged)
    diverged: float = 100.0       # per unit of the fraction of ticks after the stop


WEIGHTS = Weights()


def run_terms(loop, record, reference_rows, namespace=DEFAULT_NAMESPACE):
    """The objective's terms of one run (RunRecord of a possibly stopped run): errors and
    thrust smoothness over the ticks it flew; fractions of all the run's ticks."""
    ticks = loop.timing.tick_count
    flown = ticks if record.stopped_tick is None else record.stopped_tick
    terms = {'stopped_tick': record.stopped_tick,
             'diverged_fraction': (ticks - flown) / ticks,
             'failsafe_fraction': float(np.sum(record.failsafe[:flown])) / ticks}
    if flown >= 2:
        metrics = compute_metrics(run_flight_log(loop, record.head(flown), reference_rows,
                                                 namespace))
        terms.update(
            position_m=float(np.linalg.norm(metrics['rms_position_error_m'])),
            attitude_deg=float(np.linalg.norm(metrics['rms_attitude_error_deg'])),
            thrust_hf_n=float(np.mean(metrics['thrust_hf_rms_n'])),
            saturated_fraction=metrics['saturated_fraction'] * flown / ticks)
    else:   # stopped at once: the bound stands for the error
        terms.update(position_m=STOP_POSITION_ERROR_M, attitude_deg=0.0, thrust_hf_n=0.0,
                     saturated_fraction=0.0)
    for key in ('position_m', 'attitude_deg', 'thrust_hf_n'):
        if not math.isfinite(terms[key]):
            terms[key] = STOP_POSITION_ERROR_M / WEIGHTS.position_m if key == 'position_m' \
                else 1e3
    return terms


def run_objective(terms, weights=WEIGHTS):
    """J of one run from its terms (module docstring)."""
    value = (terms['position_m'] / weights.position_m
             + terms['attitude_deg'] / weights.attitude_deg
             + terms['thrust_hf_n'] / weights.thrust_hf_n
             + weights.saturated * terms['saturated_fraction']
             + weights.failsafe * terms['failsafe_fraction'])
    if terms['stopped_tick'] is not None:
        value += weights.stopped + weights.diverged * terms['diverged_fraction']
    return float(value)


def evaluate_batch(task):
    """Worker: (client fingerprint, merged parameters of each lane, early-stop options)
    through the batched engine; returns each lane's objective terms."""
    fingerprint, merged_runs, stop = task
    if source_fingerprint() != fingerprint:
        raise ControlError(f'this worker runs {source_fingerprint()}, the client '
                           f'{fingerprint}; install the same vr_uav on every worker')
    batch = BatchLoop(merged_runs, DEFAULT_NAMESPACE)
    records = batch.run(**stop)
    return [run_terms(loop, record, batch.reference_rows[:, :, lane])
            for lane, (loop, record) in enumerate(zip(batch.loops, records, strict=True))]


def stop_options(loop_ticks):
    return {'stop_position_error_m': STOP_POSITION_ERROR_M,
            'stop_saturated_ticks': max(1, int(STOP_SATURATED_FRACTION * loop_ticks))}
