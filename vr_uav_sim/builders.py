"""Config -> the truth's cores: one builder per sim role (plant, wind), shared by the nodes
and the offline runner, so both resolve the same YAML into the same objects.

Every builder takes the flat parameter dict a node resolves (vr_uav_msgs_py.params_file) and
raises SimError (a ValueError) naming the parameter and the limit.
"""
from dataclasses import dataclass
import math

import numpy as np

from vr_uav_msgs_py.parameters import ACTUATORS, DRAG, GROUND, ROTOR, SENSORS, section_keys
from vr_uav_msgs_py.params_file import finite_or_inf, nest
from vr_uav_sim.actuators import ActuatorParams
from vr_uav_sim.aero import DragParams
from vr_uav_sim.errors import SimError
from vr_uav_sim.faults import fault_from_config
from vr_uav_sim.plant import Plant, initial_state
from vr_uav_sim.rotor_physics import GroundParams, RotorParams
from vr_uav_sim.sensors import SensorModel, SensorParams
from vr_uav_sim.uncertainty import make_profile
from vr_uav_sim.vehicle import VehicleParams, refuse_unknown, require_finite
from vr_uav_sim.wind_spec import make_wind


@dataclass(frozen=True)
class Timing:
    """Lockstep timing: a control tick every `period_ns`, `substeps` plant steps per tick."""

    control_rate_hz: float
    plant_dt_s: float
    duration_s: float

    def __post_init__(self):
        require_finite('control_rate_hz', self.control_rate_hz, low=0.0, low_open=True,
                       error=SimError)
        require_finite('plant_dt_s', self.plant_dt_s, low=0.0, low_open=True,
                       error=SimError)
        require_finite('duration_s', self.duration_s, low=0.0, low_open=True,
                       error=SimError)
        ratio = 1.0 / (self.control_rate_hz * self.plant_dt_s)
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise SimError(f'control_rate_hz {self.control_rate_hz} must divide the plant '
                               f'rate {1.0 / self.plant_dt_s:g} Hz (plant_dt_s '
                               f'{self.plant_dt_s}) into a whole number of plant steps per tick')
        if abs(1e9 / self.control_rate_hz - round(1e9 / self.control_rate_hz)) > 1e-3:
            raise SimError(f'control_rate_hz {self.control_rate_hz} must give a whole '
                               'number of nanoseconds per tick')

    @property
    def substeps(self):
        return int(round(1.0 / (self.control_rate_hz * self.plant_dt_s)))

    @property
    def period_ns(self):
        return int(round(1e9 / self.control_rate_hz))

    @property
    def control_dt_s(self):
        return self.period_ns * 1e-9

    @property
    def tick_count(self):
        return int(round(self.duration_s * self.control_rate_hz))


def timing(params):
    return Timing(float(params['control_rate_hz']), float(params['plant_dt_s']),
                  float(params['duration_s']))


def vehicle(params):
    return VehicleParams.from_mapping(nest(params, 'vehicle'))


def actuator_params(params):
    """ActuatorParams from `actuators.*` (degrees in YAML, 0 = none for rates and limits)."""
    config = nest(params, 'actuators')
    refuse_unknown(config, section_keys(ACTUATORS, 'actuators'), 'actuators')
    return ActuatorParams(
        rotor_time_constant_s=float(config.get('rotor_time_constant_s', 0.0)),
        tilt_bandwidth_hz=finite_or_inf(config.get('tilt_bandwidth_hz', 0.0)),
        tilt_rate_limit_radps=math.radians(finite_or_inf(config.get('tilt_rate_limit_dps', 0.0))),
        thrust_min_n=float(config.get('thrust_min_n', 0.0)),
        thrust_max_n=finite_or_inf(config.get('thrust_max_n', 0.0)),
        tilt_max_rad=math.radians(finite_or_inf(config.get('tilt_max_deg', 0.0))))


def sensor_params(params):
    config = nest(params, 'sensors')
    refuse_unknown(config, section_keys(SENSORS, 'sensors'), 'sensors')
    return SensorParams(
        delay_s=float(config.get('delay_s', 0.0)),
        position_noise_m=float(config.get('position_noise_m', 0.0)),
        velocity_noise_mps=float(config.get('velocity_noise_mps', 0.0)),
        attitude_noise_rad=math.radians(float(config.get('attitude_noise_deg', 0.0))),
        angular_rate_noise_radps=math.radians(float(config.get('angular_rate_noise_dps', 0.0))))


def drag_params(params):
    config = nest(params, 'drag')
    refuse_unknown(config, section_keys(DRAG, 'drag'), 'drag')
    return DragParams(air_density_kgpm3=float(config.get('air_density_kgpm3', 1.225)),
                      drag_area_body_m2=tuple(config.get('cd_area_m2', (0.0, 0.0, 0.0))),
                      center_of_pressure_body_m=tuple(config.get('center_of_pressure_m',
                                                                 (0.0, 0.0, 0.0))))


def rotor_params(params):
    """RotorParams from `rotor.*` (0 = none for the speed ceiling; absent = off)."""
    config = nest(params, 'rotor')
    refuse_unknown(config, section_keys(ROTOR, 'rotor'), 'rotor')
    return RotorParams(
        inertia_kg_m2=float(config.get('inertia_kg_m2', 0.0)),
        tilt_inertia_kg_m2=float(config.get('tilt_inertia_kg_m2', 0.0)),
        motor_time_constant_s=float(config.get('motor_time_constant_s', 0.0)),
        speed_min_radps=float(config.get('speed_min_radps', 0.0)),
        speed_max_radps=finite_or_inf(config.get('speed_max_radps', 0.0)),
        drag_coeff=float(config.get('drag_coeff', 0.0)),
        flap_coeff=float(config.get('flap_coeff', 0.0)))


def ground_params(params):
    """GroundParams from `ground.*` (absent = no ground)."""
    config = nest(params, 'ground')
    refuse_unknown(config, section_keys(GROUND, 'ground'), 'ground')
    enabled = config.get('enabled', False)
    if not isinstance(enabled, bool):
        raise SimError(f'ground.enabled must be true or false (got {enabled!r})')
    return GroundParams(enabled=enabled, height_m=float(config.get('height_m', 0.0)),
                        crash_speed_mps=float(config.get('crash_speed_mps', 2.0)))


def fault_params(params):
    """RotorFault from `faults.*` (absent = none; vr_uav_sim.faults)."""
    return fault_from_config(nest(params, 'faults'))


def seeds(params):
    """Independent child seeds (wind, sensors) from the root `seed`."""
    seed = int(params.get('seed', 0))
    if seed < 0:
        raise SimError(f'seed must be >= 0 (got {seed})')
    wind_seed, sensor_seed = np.random.SeedSequence(seed).spawn(2)
    return wind_seed, sensor_seed


def build_plant(params):
    """(Plant, SensorModel) of the plant node."""
    config = vehicle(params)
    time = timing(params)
    plant = Plant(config, dt_s=time.plant_dt_s, vehicle_kind=params.get('vehicle_kind', 'vr_uav'),
                  uncertainty=make_profile(params.get('uncertainty_profile', 'none'), config),
                  actuators=actuator_params(params), drag=drag_params(params),
                  state=initial_state(params.get('initial_position_m', (0.0, 0.0, 0.0))),
                  rotor=rotor_params(params), ground=ground_params(params),
                  fault=fault_params(params))
    sensors = SensorModel(sensor_params(params), time.plant_dt_s, seeds(params)[1])
    sensors.push(plant.measurement())
    return plant, sensors


def _wind_spec(params):
    """Nested wind spec for `make_wind` from flat `wind.*` parameters.

    `wind.model` names the model; a model's parameters sit under `wind.<model>.*`; a
    composite lists its parts by name in `wind.parts`.
    """
    config = nest(params, 'wind')
    model = config.get('model', 'none')

    def part(name):
        return {'model': name, **nest(config, name)}

    if model == 'composite':
        return {'model': 'composite', 'parts': [part(name) for name in config.get('parts', [])]}
    return part(model)


def build_wind(params):
    time = timing(params)
    return make_wind(_wind_spec(params), time.control_dt_s, seeds(params)[0],
                     float(params.get('wind_scale', 1.0)))
