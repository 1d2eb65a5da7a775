"""Soak, the CI version of bench/soak.py: one minute of 250 Hz lockstep through the six-process
graph (paper_6_3, ARCFC, duration_s from a calibration run so the lockstep phase lasts about
60 s of wall time). Every node's VmRSS grows less than 10 % from the baseline to the end, and
no lockstep message is missing from the bag.

Baseline: the benchmark takes it after the first minute; a 60 s run has no "after the first
minute", so it is taken 20 s into lockstep: past start-up and the filling of the writers'
lockstep histories (depth 1000 = 4 s of sim time, ~10 s of wall time at the graph's usual
RTF ~0.4), leaving about the last 40 s to show growth (fewer if the load rises after the
calibration run). Only figures are asserted, never how long anything took.
"""
import importlib.util
import os
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / 'bench' / 'soak.py'
MINUTES = 1.0  # min of lockstep wall time
WARMUP_S = 20.0  # s of lockstep wall time before the RSS baseline


def load_bench():
    spec = importlib.util.spec_from_file_location('soak_bench', BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bench = load_bench()
# Nodes that declare duration_s and must run the soak length (the recorder has no end time).
TIMED_ROLES = tuple(role for role in bench.NODES if role != 'recorder')


@pytest.fixture(scope='module')
def result(tmp_path_factory):
    """One 60 s soak in its own ROS domain (70-79), discovery on this host."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        soaked = bench.soak(tmp_path_factory.mktemp('soak'), 70 + os.getpid() % 10,
                            minutes=MINUTES, warmup_s=WARMUP_S)
    print(bench.report(soaked))  # the figures, shown with -s or -rP
    return soaked


def test_every_node_was_sampled_after_the_warm_up(result):
    # soak() refuses a missing node and summarize_memory fewer than 2 samples; what is left
    # to check is that the baseline is a real process's RSS.
    for node in result.nodes.values():
        assert node.warmup_kb > 10_000, node.role  # kB: a Python + rclpy process


def test_rss_of_every_node_grows_less_than_10_percent(result):
    growth = {role: round(node.growth_pct, 2) for role, node in result.nodes.items()}
    assert all(value < bench.GROWTH_TARGET_PCT for value in growth.values()), growth


def test_every_timed_node_ran_the_soak_length(result):
    assert result.ticks == round(result.sim_seconds * 250.0) == result.plant_ticks
    assert result.ticks > 0
    for role in TIMED_ROLES:
        assert result.durations[role] == result.sim_seconds, role


def test_no_lockstep_message_is_dropped(result):
    for topic, count in result.counts.items():
        assert (count.count, count.dropped, count.extra) == (result.ticks, 0, 0), topic


def test_header_less_messages_are_logged_at_their_own_tick(result):
    """eta_hat and constraint_error are published right after wrench_cmd, whose stamp the
    recorder gives them: each is logged at the tick it belongs to, whatever the load."""
    late = {topic: count.late for topic, count in result.counts.items() if not count.stamped}
    assert len(late) == 2 and not any(late.values()), late
