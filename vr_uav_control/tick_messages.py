"""A lockstep Tick as the messages the node graph publishes for it (for the offline bag).

Each function here is the conversion the matching node performs, so the offline bag and the
graph's bag carry the same topics, types, frames and values.
"""
from vr_uav_control.allocator import FALLBACK, fallback_sentence
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py import topics
from vr_uav_sim.stepping import rotor_speed_radps


def tick_messages(tick, thrust_coeff, namespace=topics.DEFAULT_NAMESPACE, fallbacks=0):
    """[(topic, msg)] for one tick, in the order the graph produces them; a tick whose
    limited solve failed adds the allocator's /diagnostics WARN (`fallbacks`: its count so
    far, the allocator node's `allocator_fallbacks`), a tick whose allocator judged rotors
    failed its 'allocator: rotors' ERROR, a tick from which the setpoint manager re-planned
    its 'setpoint: mission' statuses."""
    stamp = tick.stamp_ns
    odometry = tick.odometry
    allocation = tick.allocation
    control = tick.control
    realized = tick.actuator_state
    messages = [
        (topics.CLOCK, conv.clock_to_msg(stamp)),
        (topics.ODOM, conv.odom_to_msg(stamp, odometry.position_m, odometry.quaternion_wxyz,
                                       odometry.velocity_body_mps,
                                       odometry.angular_velocity_body_radps)),
        (topics.ACTUATOR_STATE, conv.actuators_to_msg(
            stamp, realized.thrust_n, realized.alpha_rad, realized.beta_rad,
            realized.rotor_speed_radps, realized.tilt_rate_radps)),
        (topics.WIND_WRENCH, conv.wrench_to_msg(stamp, tick.wind.force_world_n,
                                                tick.wind.torque_world_nm, topics.WORLD_FRAME)),
        (topics.WIND_VELOCITY, conv.vector3_to_msg(stamp, tick.wind.air_velocity_world_mps,
                                                   topics.WORLD_FRAME)),
        (topics.REFERENCE, conv.reference_to_msg(stamp, *tick.reference_wire)),
        (topics.WRENCH_CMD, conv.wrench_to_msg(stamp, control.force_body_n,
                                               control.torque_body_nm, topics.BODY_FRAME)),
        (topics.ETA_HAT, conv.float64_to_msg(control.eta_hat)),
        (topics.CONSTRAINT_ERROR, conv.float64_array_to_msg(control.constraint_error)),
        (topics.ACTUATOR_CMD, conv.actuators_to_msg(
            stamp, allocation.thrust_n, allocation.alpha_rad, allocation.beta_rad,
            rotor_speed_radps(allocation.thrust_n, thrust_coeff))),
        (topics.UNALLOCATED, conv.wrench_to_msg(stamp, allocation.unallocated[:3],
                                                allocation.unallocated[3:], topics.BODY_FRAME)),
    ]
    if tick.rotors_judged is not None:
        messages.append((topics.DIAGNOSTICS, conv.allocator_rotors_to_msg(
            stamp, tick.rotors_judged, namespace)))
    messages += [(topics.DIAGNOSTICS, conv.setpoint_mission_to_msg(stamp, warn, sentence,
                                                                   namespace))
                 for warn, sentence in tick.mission_said]
    if allocation.status.startswith(FALLBACK):
        solver_status = allocation.status.removeprefix(FALLBACK)
        messages.append((topics.DIAGNOSTICS, conv.allocator_fallback_to_msg(
            stamp, fallback_sentence(solver_status, stamp, fallbacks), solver_status, fallbacks,
            namespace)))
    return messages


def crash_message(stamp_ns, crash):
    """plant/crash of Plant.crash = (t_s, speed m/s), stamped at the first tick after it."""
    return conv.vector3_to_msg(stamp_ns, (crash[0], crash[1], 0.0), topics.WORLD_FRAME)


def resolve(namespace, topic):
    """Absolute topic name as the graph's recorder sees it."""
    return topics.full_name(namespace, topic)
