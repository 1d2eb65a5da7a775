"""`vr_uav_offline`: a scenario through the cores in one Python loop (no DDS), recorded to a
rosbag2 MCAP bag with the node graph's topics, plus metrics.json computed from that bag.

    vr_uav_offline --scenario paper_6_3 --controller smc --wind-scale 2 --out out/smc
"""
import argparse
import json
from pathlib import Path
import sys

from vr_uav_control.errors import ControlError
from vr_uav_control.flight_log import load_flight
from vr_uav_control.lockstep import LockstepLoop
from vr_uav_control.markers_ros import marker_feed, write_frames
from vr_uav_control.metrics import compute_metrics, finite_or_none
from vr_uav_control.tick_messages import crash_message, resolve, tick_messages
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagWriter
from vr_uav_msgs_py.errors import MsgsError
from vr_uav_msgs_py.params_file import (
    description,
    node_parameters,
    read_params_files,
    refuse_unknown_parameters,
    scenario_files,
)
from vr_uav_msgs_py.roster import CONTROLLER_KINDS, SIMULATED_ROLES, VEHICLE_KINDS


def add_scenario_arguments(parser, out=True):
    """Options shared by the offline runner, the bring-up and the campaign (and the launch
    file, without `--out`: its bag folder is a launch argument)."""
    parser.add_argument('--scenario', required=True,
                        help='scenario name in config/scenarios/ or a YAML path')
    parser.add_argument('--controller', choices=CONTROLLER_KINDS)
    parser.add_argument('--vehicle', choices=VEHICLE_KINDS)
    parser.add_argument('--wind-scale', type=float)
    parser.add_argument('--seed', type=int)
    parser.add_argument('--control-rate', type=float, metavar='HZ')
    parser.add_argument('--params-file', action='append', default=[], metavar='YAML',
                        help='extra ros__parameters file applied last (repeatable)')
    if out:
        parser.add_argument('--out', required=True, type=Path, help='output folder')


def run_argv(scenario, out, controller=None, vehicle=None, wind_scale=None, seed=None,
             control_rate=None, params_files=()):
    """The command-line words of one run (vr_uav_offline, vr_uav_bringup); None: the
    scenario's value."""
    argv = ['--scenario', str(scenario), '--out', str(out)]
    for option, value in (('--controller', controller), ('--vehicle', vehicle),
                          ('--wind-scale', wind_scale), ('--seed', seed),
                          ('--control-rate', control_rate)):
        if value is not None:
            argv += [option, repr(value) if isinstance(value, float) else str(value)]
    for path in params_files:
        argv += ['--params-file', str(path)]
    return argv


def run_arguments(*args, **options):
    """run_argv(...) parsed by the runners' own parser: the one way to build a run's
    arguments in code (the demo, the campaign)."""
    parser = argparse.ArgumentParser()
    add_scenario_arguments(parser)
    return parser.parse_args(run_argv(*args, **options))


def resolve_parameters(args):
    """Merged parameters: base config, scenario, extra files, then the command-line options.
    MsgsError (one sentence) for a name in any file's any section that no vr_uav node
    declares, as the nodes refuse it (params_file.refuse_unknown_parameters): every tool's
    parameters resolve here, so none runs an experiment other than the one written."""
    files = scenario_files(args.scenario) + list(args.params_file)
    refuse_unknown_parameters(files, topics.DEFAULT_NAMESPACE)
    merged = read_params_files(files)
    # Sections as written (params_file keeps rcl's names); the bring-up's overrides.yaml
    # writes the same ones, so both read the options through the same table entries.
    overrides = {'/**/controller': ('controller', args.controller),
                 '/**': ('vehicle_kind', args.vehicle),
                 '/**/wind': ('wind_scale', args.wind_scale)}
    for section, (name, value) in overrides.items():
        if value is not None:
            merged.setdefault(section, {})[name] = value
    for name, value in (('seed', args.seed), ('control_rate_hz', args.control_rate)):
        if value is not None:
            merged.setdefault('/**', {})[name] = float(value) if name != 'seed' else int(value)
    return merged


def run(merged, out_dir, namespace=topics.DEFAULT_NAMESPACE):
    """Run the scenario, write out_dir/bag and out_dir/metrics.json; return the metrics."""
    loop = LockstepLoop(merged, namespace)
    thrust_coeff = loop.plant.vehicle.thrust_coeff
    # The visualizer's markers, built from the bytes written, as the node builds them.
    feed = marker_feed(loop.params['setpoint'], node_parameters(merged, 'visualizer',
                                                                namespace))
    with BagWriter(Path(out_dir) / 'bag') as bag:
        for node in SIMULATED_ROLES:
            document = description(node, node_parameters(merged, node, namespace))
            bag.write_msg(resolve(namespace, topics.DESCRIPTION),
                          conv.description_to_msg(document), 0)
        crash_topic, crash_sent = resolve(namespace, topics.CRASH), False
        stamp_ns = 0
        for tick in loop.ticks():
            stamp_ns = tick.stamp_ns
            if not crash_sent and loop.plant.crash is not None:   # as plant_node sends it
                bag.write_msg(crash_topic, crash_message(stamp_ns, loop.plant.crash), stamp_ns)
                crash_sent = True
            messages = tick_messages(tick, thrust_coeff, namespace, loop.allocator.fallbacks)
            for topic, msg in messages:
                bag.write_msg(resolve(namespace, topic), msg, tick.stamp_ns)
            if feed.wants(tick.stamp_ns):
                write_frames(bag, namespace, feed, messages)
        if not crash_sent and loop.plant.crash is not None:   # in the last period
            stamp_ns += loop.timing.period_ns
            bag.write_msg(crash_topic, crash_message(stamp_ns, loop.plant.crash), stamp_ns)
    return write_metrics(out_dir)


def write_metrics(out_dir):
    """out_dir/metrics.json from out_dir/bag (any runner's bag); returns the metrics."""
    metrics = finite_or_none(compute_metrics(load_flight(Path(out_dir) / 'bag')))
    (Path(out_dir) / 'metrics.json').write_text(json.dumps(metrics, indent=2, sort_keys=True)
                                                + '\n', encoding='utf-8')
    return metrics


def main(argv=None):
    parser = argparse.ArgumentParser(prog='vr_uav_offline', description=__doc__.split('\n')[0])
    add_scenario_arguments(parser)
    args = parser.parse_args(argv)
    try:
        metrics = run(resolve_parameters(args), args.out)
    except (ControlError, MsgsError, ValueError) as error:
        print(f'vr_uav_offline: {error}', file=sys.stderr)
        return 2
    print(json.dumps({key: metrics[key] for key in ('scenario', 'controller', 'vehicle',
                                                    'rms_position_error_m',
                                                    'rms_attitude_error_deg',
                                                    'max_horizontal_drift_m')}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
