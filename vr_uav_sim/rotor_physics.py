"""What the control model (Eq. 14) leaves out of a real vector-rotor: rotor gyroscopics, the
spin-up and tilt-assembly reactions, a motor model on rotor speed, rotor drag (H-force) and
blade flapping, and the ground. Every effect is off unless its parameter turns it on, and with
all of them off the plant takes its paper path (vr_uav_sim.plant), bit for bit.

Per rotor i (body axes FLU, n_i the thrust axis of Eq. 6, eps_i the Eq. 7 reaction sign; a
rotor spins about +n_i with the sense s_i = -eps_i, the opposite of its drag torque):

    Omega_i_dot = (Omega_cmd,i - Omega_i) / tau_m          motor (first order on speed)
    Omega_cmd,i = clamp(sqrt(T_cmd,i / s_f,nominal), Omega_min, Omega_max)
    thrust      = s_f Omega_i^2 n_i, drag torque eps_i s_m Omega_i^2 n_i     (Eqs. 7-12)
    h_i         = s_i I_r Omega_i n_i + I_t w_rel,i        rotor spin + tilting assembly
    w_rel,i     = alpha_dot e_y + beta_dot (cos a, 0, -sin a)   (R = R_y(alpha) R_x(beta))
    tau_gyro,i  = -(omega_B x h_i + dh_i/dt)               gyroscopic + spin-up + tilt reaction
    v_i         = R^T (v - v_air) + omega_B x r_i          rotor hub velocity through the air
    H_i         = -k_d Omega_i (v_i - (v_i . n_i) n_i)     rotor drag in the disc plane, at r_i
    M_flap,i    = -k_flap Omega_i (v_i x n_i)              blade flapping moment

Within one plant step the realized tilts move linearly from the previous step's to this
step's (rate = change / dt, the servo's rate), the tilt acceleration is the change of that rate
over the step, and the rotor speeds are four more states integrated by the same RK4 (the
motor command is held over the step). With tau_m = 0 the speed is the command (no spin-up
torque). RotorPy (Folk et al., spencerfolk/rotorpy, vehicles/multirotor.py) has the same H and
M_flap forms and the first-order motor; rotor gyroscopics and tilting are ours.

Ground (a rule, not a contact model): after each plant step, a vehicle below the ground height
is put back on it with its velocity and body rates zeroed (no bounce, no slide: skids on
grass at landing speeds); at zero thrust it therefore rests, and it lifts off as soon as its
thrust exceeds its weight (the free step ends above the ground). A touch-down faster than
crash_speed_mps is a crash: the truth is frozen from that step on (the run is over) and the
time and speed are kept (Plant.crash, metrics.json `crashed`, `crash_s`, `crash_speed_mps`).
"""
from dataclasses import dataclass
import math

from vr_uav_sim.aero import drag_wrench_values
from vr_uav_sim.errors import SimError
from vr_uav_sim.lanes import rigid_body_rates, rotation_values
from vr_uav_sim.vehicle import require_finite


@dataclass(frozen=True)
class RotorParams:
    """The rotors' physics beyond Eqs. 6-13; 0 turns each effect off (the paper)."""

    inertia_kg_m2: float = 0.0           # I_r, spinning rotor + motor bell about n_i, kg m^2
    tilt_inertia_kg_m2: float = 0.0      # I_t, tilting assembly about its tilt axes, kg m^2
    motor_time_constant_s: float = 0.0   # tau_m, first order on rotor speed, s (0: ideal)
    speed_min_radps: float = 0.0         # Omega_min, rad/s
    speed_max_radps: float = math.inf    # Omega_max, rad/s (inf: none)
    drag_coeff: float = 0.0              # k_d, H-force, N / ((rad/s) (m/s))
    flap_coeff: float = 0.0              # k_flap, flapping moment, N m / ((rad/s) (m/s))

    def __post_init__(self):
        for name in ('inertia_kg_m2', 'tilt_inertia_kg_m2', 'motor_time_constant_s',
                     'speed_min_radps', 'drag_coeff', 'flap_coeff'):
            require_finite(f'rotor.{name}', getattr(self, name), low=0.0)
        if not (self.speed_max_radps > self.speed_min_radps):
            raise SimError(f'rotor.speed_max_radps must exceed rotor.speed_min_radps '
                           f'({self.speed_min_radps}) (got {self.speed_max_radps})')

    @property
    def enabled(self):
        """True when the plant must take the physical-rotor path."""
        return (self.inertia_kg_m2 > 0.0 or self.tilt_inertia_kg_m2 > 0.0
                or self.motor_time_constant_s > 0.0 or self.drag_coeff > 0.0
                or self.flap_coeff > 0.0 or self.speed_min_radps > 0.0
                or math.isfinite(self.speed_max_radps))

    def values(self):
        """(I_r, I_t, 1 / tau_m (0: ideal), k_d, k_flap) as floats: what `derivative` reads."""
        rate = 0.0 if self.motor_time_constant_s == 0.0 else 1.0 / self.motor_time_constant_s
        return (self.inertia_kg_m2, self.tilt_inertia_kg_m2, rate, self.drag_coeff,
                self.flap_coeff)


@dataclass(frozen=True)
class GroundParams:
    """The ground rule (module docstring); off by default (the paper flies in free space)."""

    enabled: bool = False
    height_m: float = 0.0                # world z of the ground, m
    crash_speed_mps: float = 2.0         # touch-down speed above which the run is a crash, m/s

    def __post_init__(self):
        require_finite('ground.height_m', self.height_m)
        require_finite('ground.crash_speed_mps', self.crash_speed_mps, low=0.0, low_open=True)


def speed_command(ops, thrust_n, inv_nominal_sf, speed_min, speed_max):
    """Omega_cmd = clamp(sqrt(T / s_f,nominal), Omega_min, Omega_max) of one rotor."""
    return ops.maximum(speed_min, ops.minimum(speed_max,
                                              ops.sqrt(ops.maximum(thrust_n, 0.0)
                                                       * inv_nominal_sf)))


def derivative(ops, x, tau, truth, held, disturbance, drag_values, gravity_mps2, rotor):
    """dx/dt of the physical plant: x is the 13 numbers of vr_uav_sim.plant plus the 4 rotor
    speeds (rad/s); tau is the time since the step began (s). held = (rotor positions 4 x
    (x, y, z) m, spin signs s_i (4), speed commands (4) rad/s, start tilts (alpha (4), beta
    (4)) rad, tilt rates (alpha (4), beta (4)) rad/s, tilt accelerations (alpha (4), beta
    (4)) rad/s^2); rotor = RotorParams.values(); the rest as in plant.derivative (its drag
    term is added by the caller's `body_drag`)."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x[:13]
    speeds = x[13:17]
    mass, jx, jy, jz, sf, sm = truth
    positions, spins, commands, (a0, b0), (ra, rb), (aa, ab) = held
    inertia, tilt_inertia, motor_rate, k_d, k_flap = rotor
    (dfx, dfy, dfz), (dtx, dty, dtz), (ax_air, ay_air, az_air) = disturbance
    rotation = rotation_values((qw, qx, qy, qz))                               # R_B^E
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    # Body velocity through the air: R^T (v - v_air).
    ux, uy, uz = vx - ax_air, vy - ay_air, vz - az_air
    bx = r00 * ux + r10 * uy + r20 * uz
    by = r01 * ux + r11 * uy + r21 * uz
    bz = r02 * ux + r12 * uy + r22 * uz
    fbx = fby = fbz = 0.0     # body force
    tx = ty = tz = 0.0        # body torque
    speed_rates = []
    for i in range(4):
        rx, ry, rz = positions[i]
        speed = speeds[i]
        speed_dot = motor_rate * (commands[i] - speed)
        speed_rates.append(speed_dot)
        a = a0[i] + ra[i] * tau
        b = b0[i] + rb[i] * tau
        sa, ca, sb, cb = ops.sin(a), ops.cos(a), ops.sin(b), ops.cos(b)
        nx, ny, nz = sa * cb, -sb, ca * cb                                      # Eq. 6
        square = speed * speed                                                  # F_i
        # Thrust s_f F_i n_i (Eq. 9) and the hub's in-plane rotor drag H_i.
        hx, hy, hz = wy * rz - wz * ry + bx, wz * rx - wx * rz + by, wx * ry - wy * rx + bz
        along = hx * nx + hy * ny + hz * nz
        drag = -k_d * speed
        px = sf * square * nx + drag * (hx - along * nx)
        py = sf * square * ny + drag * (hy - along * ny)
        pz = sf * square * nz + drag * (hz - along * nz)
        fbx += px
        fby += py
        fbz += pz
        # r_i x force, the drag torque eps_i s_m F_i n_i (Eq. 12; eps_i = -s_i), flapping.
        reaction = -spins[i] * sm * square
        flap = -k_flap * speed
        tx += ry * pz - rz * py + reaction * nx + flap * (hy * nz - hz * ny)
        ty += rz * px - rx * pz + reaction * ny + flap * (hz * nx - hx * nz)
        tz += rx * py - ry * px + reaction * nz + flap * (hx * ny - hy * nx)
        # Internal angular momentum h_i: the spin s_i I_r Omega_i n_i and the tilting
        # assembly's I_t w_rel (w_rel = ra e_y + rb e_x', e_x' = (cos a, 0, -sin a)).
        spin = spins[i] * inertia
        mx = spin * speed * nx + tilt_inertia * rb[i] * ca
        my = spin * speed * ny + tilt_inertia * ra[i]
        mz = spin * speed * nz - tilt_inertia * rb[i] * sa
        # dh/dt: spin-up, the tilting axis (n_dot = w_rel x n) and the assembly's acceleration.
        relx, rely, relz = rb[i] * ca, ra[i], -rb[i] * sa
        ndx, ndy, ndz = rely * nz - relz * ny, relz * nx - relx * nz, relx * ny - rely * nx
        dmx = spin * (speed_dot * nx + speed * ndx) + tilt_inertia * (
            ab[i] * ca - rb[i] * ra[i] * sa)
        dmy = spin * (speed_dot * ny + speed * ndy) + tilt_inertia * aa[i]
        dmz = spin * (speed_dot * nz + speed * ndz) - tilt_inertia * (
            ab[i] * sa + rb[i] * ra[i] * ca)
        tx -= wy * mz - wz * my + dmx                                           # -(w x h + h_dot)
        ty -= wz * mx - wx * mz + dmy
        tz -= wx * my - wy * mx + dmz
    fx = r00 * fbx + r01 * fby + r02 * fbz + dfx
    fy = r10 * fbx + r11 * fby + r12 * fbz + dfy
    fz = r20 * fbx + r21 * fby + r22 * fbz + dfz
    tx = tx + r00 * dtx + r10 * dty + r20 * dtz
    ty = ty + r01 * dtx + r11 * dty + r21 * dtz
    tz = tz + r02 * dtx + r12 * dty + r22 * dtz
    if drag_values is not None:
        force, torque = body_drag(ops, drag_values, (ax_air, ay_air, az_air), (vx, vy, vz),
                                  rotation)
        fx, fy, fz = fx + force[0], fy + force[1], fz + force[2]
        tx, ty, tz = tx + torque[0], ty + torque[1], tz + torque[2]
    return [*rigid_body_rates(x, (fx, fy, fz), (tx, ty, tz), mass, (jx, jy, jz), gravity_mps2),
            *speed_rates]


def body_drag(ops, drag_values, air_velocity, velocity, rotation):
    """The airframe's quadratic drag (vr_uav_sim.aero), lanes' `enabled` applied."""
    coefficients, centre, enabled = drag_values
    force, torque = drag_wrench_values(ops, (coefficients, centre), air_velocity, velocity,
                                       rotation)
    if enabled is not None:
        force = [ops.select(enabled, f, 0.0) for f in force]
        torque = [ops.select(enabled, t, 0.0) for t in torque]
    return force, torque


def rk4_step(ops, x, t0_s, h_s, truth_at, held, disturbance, drag_values, gravity_mps2, rotor):
    """x (17 numbers) after one RK4 step of h_s from t0_s, quaternion renormalized."""
    half = 0.5 * h_s
    common = (held, disturbance, drag_values, gravity_mps2, rotor)
    k1 = derivative(ops, x, 0.0, truth_at(t0_s), *common)
    middle = truth_at(t0_s + half)
    k2 = derivative(ops, _axpy(x, half, k1), half, middle, *common)
    k3 = derivative(ops, _axpy(x, half, k2), half, middle, *common)
    k4 = derivative(ops, _axpy(x, h_s, k3), h_s, truth_at(t0_s + h_s), *common)
    sixth = h_s / 6.0
    x = [a + sixth * (b1 + 2.0 * (b2 + b3) + b4)
         for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
    qw, qx, qy, qz = x[6:10]
    norm = ops.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    x[6:10] = (qw / norm, qx / norm, qy / norm, qz / norm)
    return x


def ground_contact(ops, x, height_m):
    """The ground rule on the state numbers after a step (13 or more; lanes: `height_m` NaN
    for a run without ground): (x, touched, speed): below `height_m` the vehicle is put on
    it, velocity and rates zeroed; `speed` is its downward speed at the step's end (m/s) and
    `touched` says the rule acted."""
    z = x[2]
    touched = z < height_m
    kept = list(x)
    kept[2] = ops.select(touched, height_m, z)
    for index in (3, 4, 5, 10, 11, 12):
        kept[index] = ops.select(touched, 0.0, x[index])
    return kept, touched, -x[5]


def _axpy(x, scale, k):
    return [a + scale * b for a, b in zip(x, k, strict=True)]
