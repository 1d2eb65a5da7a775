"""`wind_node` (node 'wind'): the disturbance generator of the lockstep graph.

On each /clock stamp t_k it samples the wind model once, at t_k, and publishes wind/wrench
(force N and torque N m about the CoM, `world` axes) and wind/velocity (air velocity m/s,
`world` axes), both stamped t_k: the plant steps only once both have arrived. Stamps are
answered once each, in order (stateful models such as Dryden need every tick).

    ros2 run vr_uav_control wind_node --ros-args --params-file config/vr_uav.yaml
"""
import sys

from geometry_msgs.msg import Vector3Stamped, WrenchStamped

from vr_uav_control.node_common import (
    DOUBLE,
    DOUBLES,
    LOCKSTEP_QOS,
    NICE,
    SCENARIO,
    SEED,
    STRING,
    STRINGS,
    WAIT_FOR_RECORDER,
    ParamSpec,
    RoleNode,
    declare_parameters,
    publish_description,
    run,
    timing_specs,
)
from vr_uav_control.scenario import build_wind
from vr_uav_msgs_py import cdr, topics


def _model_specs(model, rows):
    return tuple(ParamSpec(f'wind.{model}.{name}', kind, unit, text, low=low, high=high)
                 for name, kind, unit, text, low, high in rows)


SPECS = (
    SCENARIO, NICE, SEED, WAIT_FOR_RECORDER, *timing_specs(),
    ParamSpec('wind_scale', DOUBLE, '1', 'multiplies the disturbance wrench and air velocities',
              low=0.0),
    ParamSpec('wind.model', STRING, '', 'wind model',
              choices=('none', 'paper_profile', 'constant', 'dryden', 'gust', 'composite')),
    ParamSpec('wind.parts', STRINGS, '', 'models summed by the composite model, by name'),
    *_model_specs('paper_profile', (
        ('peak_force_n', DOUBLES, 'N', 'peak disturbance force, world axes', None, None),
        ('peak_torque_nm', DOUBLES, 'N m', 'peak disturbance torque, world axes', None, None),
        ('ramp_start_s', DOUBLE, 's', 'envelope leaves 0', 0.0, None),
        ('ramp_end_s', DOUBLE, 's', 'envelope reaches 1', 0.0, None),
        ('hold_end_s', DOUBLE, 's', 'envelope starts to decay', 0.0, None),
        ('decay_end_s', DOUBLE, 's', 'envelope back at 0', 0.0, None),
        ('turbulence_fraction', DOUBLE, '1', 'peak oscillation / envelope', 0.0, 1.0),
        ('turbulence_band_hz', DOUBLES, 'Hz', 'oscillation band [low, high]', None, None),
        ('scale', DOUBLE, '1', 'multiplies the whole wrench', 0.0, None))),
    *_model_specs('dryden', (
        ('wind_speed_20ft_mps', DOUBLE, 'm/s', 'mean wind speed at 20 ft', 0.0, None),
        ('altitude_m', DOUBLE, 'm', 'height above ground (MIL-F-8785C low altitude)', 0.0,
         304.8),
        ('mean_wind_world_mps', DOUBLES, 'm/s', 'mean wind, world axes', None, None),
        ('sigma_u_mps', DOUBLE, 'm/s', 'longitudinal intensity override', 0.0, None),
        ('sigma_v_mps', DOUBLE, 'm/s', 'lateral intensity override', 0.0, None),
        ('sigma_w_mps', DOUBLE, 'm/s', 'vertical intensity override', 0.0, None),
        ('min_airspeed_mps', DOUBLE, 'm/s', 'floor of the airspeed in the filters', 0.0, None))),
    *_model_specs('gust', (
        ('amplitude_world_mps', DOUBLES, 'm/s', 'peak gust velocity, world axes', None, None),
        ('start_s', DOUBLE, 's', 'gust onset', 0.0, None),
        ('duration_s', DOUBLE, 's', 'gust length', 0.0, None))),
    *_model_specs('constant', (
        ('velocity_world_mps', DOUBLES, 'm/s', 'steady air velocity, world axes', None, None),)),
)


class WindNode(RoleNode):
    """Answers each /clock tick with the wind sample at that stamp."""

    ROLE = 'wind'

    def configure(self):
        self.params = declare_parameters(self, self.ROLE, SPECS)
        self.wind = build_wind(self.params)
        self._received_ns = -1
        self._pending_ns = []       # stamps held until the output gate opens
        self._wrench_pub = self.create_publisher(WrenchStamped, topics.WIND_WRENCH, LOCKSTEP_QOS)
        self._velocity_pub = self.create_publisher(Vector3Stamped, topics.WIND_VELOCITY,
                                                   LOCKSTEP_QOS)
        self._description_pub = publish_description(self, self.ROLE, self.params)
        self.gate_outputs({topics.WIND_WRENCH: self._wrench_pub,
                           topics.WIND_VELOCITY: self._velocity_pub},
                          self.params['wait_for_recorder'], self._answer)
        self.subscribe_clock(self._on_clock)

    def _on_clock(self, stamp_ns):
        if stamp_ns <= self._received_ns:
            return
        self._received_ns = stamp_ns
        self._pending_ns.append(stamp_ns)
        if self.outputs_matched:
            self._answer()

    def _answer(self):
        for stamp_ns in self._pending_ns:
            sample = self.wind.sample(stamp_ns * 1e-9)
            self._wrench_pub.publish(cdr.encode_wrench(
                stamp_ns, sample.force_world_n, sample.torque_world_nm, topics.WORLD_FRAME))
            self._velocity_pub.publish(cdr.encode_vector3(
                stamp_ns, sample.air_velocity_world_mps, topics.WORLD_FRAME))
        self._pending_ns.clear()


def main(args=None):
    return run(WindNode, args)


if __name__ == '__main__':
    sys.exit(main())
