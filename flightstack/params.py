"""The one parameter registry: every gain, noise setting and limit of the flight stack, declared once.

Each parameter has its MAVLink name (at most 16 characters), type, default, min, max, unit, description
and whether it may change in flight (those that may not, the model the controller assumes and the IMU's
mounting, are refused while the vehicle is armed). Values are SI, angles in radians. The registry feeds the
controllers (through `flightstack.config`), and later the PARAM protocol, the ground station and the log.
"""

import math
from dataclasses import dataclass
from typing import Callable, Iterable

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Param:
    name: str
    kind: type  # int or float
    default: float
    min: float
    max: float
    unit: str
    description: str
    in_flight: bool = True

    def __post_init__(self):
        if not (1 <= len(self.name) <= 16) or not self.name.replace("_", "").isalnum() or self.name.upper() != self.name:
            raise ValueError(f"bad parameter name {self.name!r}")
        if not (self.min <= self.default <= self.max):
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")


def _p(name, kind, default, lo, hi, unit, description, in_flight=True) -> Param:
    return Param(name, kind, kind(default), kind(lo), kind(hi), unit, description, in_flight)


# Table 2.8 gains are defaults; where simulation demanded another value the reason is in the description.
PARAMETERS: tuple[Param, ...] = (
    # --- backstepping controller, Fig. 2.1 ---
    _p("BS_POS_A1", float, 0.7, 0.01, 20.0, "1/s", "Position loop gain A_xi1 (2.31), Table 2.8."),
    _p("BS_POS_A2", float, 0.525, 0.01, 20.0, "1/s", "Position loop gain A_xi2 (2.31), Table 2.8."),
    _p("BS_ATT_A1", float, 10.5, 0.1, 100.0, "1/s", "Attitude loop gain A_eta1 (2.42), Table 2.8."),
    _p("BS_ATT_A2", float, 7.0, 0.1, 100.0, "1/s", "Attitude loop gain A_eta2 (2.42), Table 2.8."),
    # Table 2.8's motor gains (0.4, 0.016) make the rotor error decay at (1 + a1 a2) / (1 + a1 + a2) =
    # 0.71 1/s: a 4.4 s spin-up before lift-off and 5.3 cm RMS cross-track on the pentagon (12.5 cm max).
    # a1 = a2 = 10 (4.8 1/s) lifts off in 0.9 s and tracks to 1.7 cm RMS (4.6 cm max), seed 1.
    _p("BS_MOT_A1", float, 10.0, 0.0, 100.0, "1/s", "Motor loop gain A_m1 (2.46). Table 2.8: 0.4 (too slow, see source)."),
    _p("BS_MOT_A2", float, 10.0, 0.0, 100.0, "1/s", "Motor loop gain A_m2 (2.46). Table 2.8: 0.016."),
    _p("BS_MOT_RATE_TAU", float, 0.1, 0.03, 1.0, "s", "Low-pass time constant of dOmega_d/dt fed forward in (2.46). A raw difference turns gyro noise into +-5 V swings and, through the rotors' reaction torque, destabilises yaw."),
    _p("BS_FULL_MODEL", int, 1, 0, 1, "", "1: model terms (2.19)-(2.21); 0: simplified terms (2.43)."),
    _p("BS_REF_ACC_FF", int, 1, 0, 1, "", "1: feed forward the reference's second derivatives; 0: assume them zero."),
    _p("BS_TILT_MAX", float, 0.5, 0.05, 1.2, "rad", "Largest roll or pitch reference the position loop may ask for."),
    _p("BS_LIFT_MIN", float, 0.5, 0.0, 10.0, "N", "Smallest total lift the position loop may ask for in flight."),
    # --- controller selection and the mu controllers of section 2.5 (flightstack/control/mu_onboard.py) ---
    _p("CTRL_TYPE", int, 0, 0, 1, "", "Controller: 0 backstepping (2.4), 1 the mu controllers (2.5), which need a motor loop faster than 0.4 s. Not while armed: switching would need a bumpless transfer.", in_flight=False),
    _p("MU_XY_FRAME", int, 0, 0, 1, "", "mu x/y controllers: 0 the heading frame (2.69) with unrotated states (the thesis); 1 also rotate their state pairs by each step's yaw increment (against the yaw coupling).", in_flight=False),
    _p("MU_MEAS_SRC", int, 0, 0, 0, "", "mu controllers' measurements: 0 the estimator's rows. 1 (raw measurements, the thesis) is not built yet.", in_flight=False),
    _p("MU_REF_BALANCE", int, 1, 0, 1, "", "1: scale each mu controller's reference input so that its DC gain equals the measurement's (no offset from r = y, which without integral action grows with |r|: Psi 1.3 %); 0: the shipped matrices as designed.", in_flight=False),
    _p("MU_TILT_COMP", int, 0, 0, 1, "", "1: mu lift f = (m g + u') / (cos Phi cos Theta) (not in the thesis); 0: f = m g + u'.", in_flight=False),
    # --- on-board model used by the controller and estimator (Table 2.6, b/d corrected) ---
    _p("MDL_MASS", float, 1.4, 0.1, 10.0, "kg", "Vehicle mass m.", in_flight=False),
    _p("MDL_ARM", float, 0.23, 0.05, 1.0, "m", "Distance l from CoG to motor axes.", in_flight=False),
    _p("MDL_LIFT_B", float, 3.05e-5, 1e-7, 1e-3, "N s^2", "Lift coefficient b (Table 2.6 reads 3.05e-1; see sim/vehicle_model.py).", in_flight=False),
    _p("MDL_DRAG_D", float, 3.05e-7, 1e-9, 1e-4, "N m s^2", "Rotor drag torque coefficient d (Table 2.6 reads 3.05e-2).", in_flight=False),
    _p("MDL_IXX", float, 1.32e-2, 1e-4, 1.0, "kg m^2", "Inertia about body x.", in_flight=False),
    _p("MDL_IYY", float, 1.32e-2, 1e-4, 1.0, "kg m^2", "Inertia about body y.", in_flight=False),
    _p("MDL_IZZ", float, 2.33e-2, 1e-4, 1.0, "kg m^2", "Inertia about body z.", in_flight=False),
    _p("MDL_IROTOR", float, 5.63e-5, 0.0, 1e-2, "kg m^2", "Rotor inertia I_r.", in_flight=False),
    _p("MDL_KT_XY", float, 0.1, 0.0, 5.0, "N s/m", "Translational drag K_t, body x and y.", in_flight=False),
    _p("MDL_KT_Z", float, 0.15, 0.0, 5.0, "N s/m", "Translational drag K_t, body z.", in_flight=False),
    _p("MDL_KR_XY", float, 0.1, 0.0, 5.0, "N m s", "Rotational drag K_r, body x and y.", in_flight=False),
    _p("MDL_KR_Z", float, 0.15, 0.0, 5.0, "N m s", "Rotational drag K_r, body z.", in_flight=False),
    _p("MDL_KOMEGA0", float, 94.37, 0.0, 1000.0, "rad/s^2", "Rotor friction k_Omega,0 (2.15).", in_flight=False),
    _p("MDL_KOMEGA1", float, 3.02, 0.0, 100.0, "1/s", "Rotor back-EMF term k_Omega,1 (2.15).", in_flight=False),
    _p("MDL_KOMEGA2", float, 0.005, 0.0, 1.0, "1/rad", "Rotor drag term k_Omega,2 (2.15).", in_flight=False),
    _p("MDL_KU", float, 139.44, 1.0, 1000.0, "rad/(V s^2)", "Rotor voltage gain k_u (2.15).", in_flight=False),
    _p("MOT_V_IDLE", float, 3.0, 0.0, 8.0, "V", "Motor voltage while armed on the floor before take-off (about 80 rad/s)."),
    _p("MOT_V_MAX", float, 16.8, 1.0, 60.0, "V", "Largest motor voltage (a full 4S LiPo); the measured battery voltage lowers it."),
    # --- EKF1 (2.55): attitude and gyro bias ---
    # Noise parameters are standard deviations in physical units. Table 2.9's R^(eta) corresponds to
    # EKF1_GYR_NSD = 0.2 deg/s, EKF1_GB_NSD = 0.04 deg/s^2, EKF1_ATT_MSD = 0.006 deg. Its measurement value
    # is 100x more confident than Table 2.7's 2 deg noise, so EKF1 then repeats the measurement noise:
    # 0.58 deg attitude RMS on the pentagon against 0.15 deg with the defaults here, which are matched to
    # the Table 2.7 sensors (sigma = range / 3, see sim/sensors.py); the bias walk is Table 2.9's.
    _p("EKF1_GYR_NSD", float, 2.0 / 3.0 * DEG, 1e-6, 1.0, "rad/s", "Gyro white noise std (w1). Table 2.9: 0.2 deg/s."),
    _p("EKF1_GB_NSD", float, 0.04 * DEG, 1e-8, 1.0, "rad/s^2", "Gyro bias random walk std (w2). Table 2.9: 0.04 deg/s^2."),
    _p("EKF1_ATT_MSD", float, 2.0 / 3.0 * DEG, 1e-8, 1.0, "rad", "Attitude measurement std (z). Table 2.9: 0.006 deg."),
    _p("EKF1_P0_ATT", float, 5.0 * DEG, 1e-6, 3.2, "rad", "Initial attitude std."),
    _p("EKF1_P0_GB", float, 1.0 * DEG, 1e-8, 1.0, "rad/s", "Initial gyro bias std."),
    # --- EKF2 (2.66): body velocity, accel bias, position ---
    # Table 2.9's R^(xi): EKF2_ACC_NSD = 0.01 m/s^2, EKF2_AB_NSD = 0.003 m/s^3, EKF2_VEL_NSD = 0.0025 m/s and,
    # since (2.66) measures y = x3 + Ts z, EKF2_POS_MSD = Ts * sqrt(3.6e-6) = 1.9e-5 m. With those the position
    # estimate is 0.88x the raw measurement's error (the target is <= 0.7x); with the defaults, 0.41x.
    _p("EKF2_ACC_NSD_XY", float, 1.0 / 3.0, 1e-6, 10.0, "m/s^2", "Accelerometer white noise std, sensor x and y (w1). Table 2.9: 0.01."),
    _p("EKF2_ACC_NSD_Z", float, 0.1 / 3.0, 1e-6, 10.0, "m/s^2", "Accelerometer white noise std, sensor z (w1). Table 2.9: 0.01."),
    _p("EKF2_AB_NSD", float, 0.003, 1e-8, 1.0, "m/s^3", "Accel bias random walk std (w2). Table 2.9: 0.003."),
    _p("EKF2_VEL_NSD", float, 0.0025, 1e-8, 10.0, "m/s", "Velocity kinematics noise std (w3). Table 2.9: 0.0025."),
    _p("EKF2_POS_MSD", float, 0.02 / 3.0, 1e-8, 1.0, "m", "Position measurement std (Ts z). Table 2.9: 1.9e-5 m."),
    _p("EKF2_P0_VEL", float, 0.1, 1e-6, 10.0, "m/s", "Initial body velocity std."),
    _p("EKF2_P0_AB", float, 0.1, 1e-6, 10.0, "m/s^2", "Initial accel bias std."),
    _p("EKF2_P0_POS", float, 0.05, 1e-6, 10.0, "m", "Initial position std."),
    # --- robust exact differentiator (Levant [39]) for the angular acceleration beta ---
    _p("RED_LIPSCHITZ", float, 30.0, 0.01, 1e4, "rad/s^3", "Bound L on |d(beta)/dt| of the differentiated body rates."),
    # --- IMU mounting A_s, p_s (known on board, section 2.4.2) ---
    _p("IMU_ROT_ROLL", float, 0.03, -3.2, 3.2, "rad", "A_s as roll of K_s in K_h.", in_flight=False),
    _p("IMU_ROT_PITCH", float, -0.02, -1.6, 1.6, "rad", "A_s as pitch of K_s in K_h.", in_flight=False),
    _p("IMU_ROT_YAW", float, math.pi / 4, -3.2, 3.2, "rad", "A_s as yaw of K_s in K_h.", in_flight=False),
    _p("IMU_POS_X", float, 0.04, -1.0, 1.0, "m", "p_s, x: IMU position in K_h.", in_flight=False),
    _p("IMU_POS_Y", float, -0.03, -1.0, 1.0, "m", "p_s, y.", in_flight=False),
    _p("IMU_POS_Z", float, 0.05, -1.0, 1.0, "m", "p_s, z.", in_flight=False),
    # --- guidance: waypoint switching (2.92)-(2.93) and reference prefilter (2.94) ---
    _p("WPT_LAMBDA", float, 0.75, 0.0, 1.0, "", "lambda of (2.92b)."),
    _p("WPT_RADIUS", float, 0.1, 0.01, 5.0, "m", "Delta xi_0 of (2.92a)."),
    _p("WPT_YAW_TOL", float, 5.0 * DEG, 0.1 * DEG, 3.2, "rad", "Delta Psi_0 of (2.93)."),
    _p("REF_TF_POS", float, 0.5, 0.01, 10.0, "s", "Prefilter time constant T_f for position (2.94)."),
    _p("REF_TF_YAW", float, 5.0, 0.01, 30.0, "s", "Prefilter time constant T_f for yaw (2.94)."),
    _p("MIS_TAKEOFF_ALT", float, 1.0, 0.2, 3.5, "m", "Take-off climbs to this height above the floor."),
    _p("LND_SPEED", float, 0.3, 0.05, 2.0, "m/s", "Descent rate of the landing reference."),
    _p("LND_DETECT_T", float, 1.0, 0.1, 10.0, "s", "Landed when still near the floor this long; then the motors stop."),
    _p("POS_SOURCE", int, 0, 0, 1, "", "Pose source of the EKFs: 0 the built-in positioning system, 1 VISION_POSITION_ESTIMATE / ATT_POS_MOCAP over MAVLink. Not while armed: the estimators would jump to the other source, or fly on dead reckoning when it is silent.", in_flight=False),
    _p("EKF2_EV_GATE", float, 5.0, 1.0, 100.0, "SD", "Innovation gate of the pose update (PX4's EKF2_EV_GATE): a pose whose position (or attitude) innovation exceeds this many standard deviations on an axis (and, for position, EKF2_EV_GATE_MIN) is not fused; after 1 s of nothing but rejected poses the filter resets to them."),
    _p("EKF2_EV_GATE_MIN", float, 0.1, 0.0, 10.0, "m", "A position innovation below this is within the gate whatever its standard deviation: the poses' latency is not modelled (20 ms at 0.5 m/s is 1 cm, 4 sigma of the positioning service's 2.5 mm), and PX4 bounds the vision noise below at 0.1 m (EKF2_EVP_NOISE)."),
    _p("EKF_EV_NOISE_MD", int, 1, 0, 1, "", "Noise of the poses that come over MAVLink: 0 the message's covariance when it has one (PX4's EKF2_EV_NOISE_MD), 1 EKF1_ATT_MSD and EKF2_POS_MSD (default: quadstack's positioning service leaves its calibration's error out of its covariance; the pentagon on its poses, 3 runs each: 2.4-3.2 cm RMS / 8.1-13.4 cm max cross-track with it, 2.6-3.0 / 7.6-8.9 cm with sitl.SERVICE_PARAMS)."),
    # --- navigation and commander ---
    _p("NAV_WP_SPACING", float, 0.4, 0.05, 3.0, "m", "Mission legs are split into waypoints this far apart: sets the cruise speed."),
    _p("NAV_MAX_ALT", float, 3.5, 0.5, 20.0, "m", "Highest take-off or mission height above home accepted."),
    _p("RTL_RETURN_ALT", float, 1.0, 0.2, 10.0, "m", "Return to launch flies home at least this high above it."),
    _p("OFB_TIMEOUT", float, 0.5, 0.05, 10.0, "s", "Offboard setpoints older than this: back to hold."),
    _p("ARM_POS_STD", float, 0.02, 0.001, 1.0, "m", "Pre-arm: largest position standard deviation of EKF2."),
    _p("ARM_ATT_STD", float, 0.01, 1e-4, 1.0, "rad", "Pre-arm: largest attitude standard deviation of EKF1."),
    _p("ARM_GB_STD", float, 0.15 * DEG, 1e-5, 1.0, "rad/s", "Pre-arm: largest gyro-bias standard deviation of EKF1 (the bias has been learned)."),
    _p("GF_ACTION", int, 2, 0, 5, "", "Geofence breach (PX4's values): 0 none, 1 warning, 2 hold at the nearest point inside, 3 return to launch, 5 land; 4 (terminate) lands too."),
    _p("GF_MARGIN", float, 0.3, 0.0, 1.0, "m", "The geofence is the room (6 m x 6 m, 4 m high) with its walls and ceiling moved in by this margin."),
    _p("GF_MAX_HOR_DIST", float, 0.0, 0.0, 100.0, "m", "Geofence: largest horizontal distance from home; 0: no limit (PX4's GF_MAX_HOR_DIST)."),
    _p("GF_MAX_VER_DIST", float, 0.0, 0.0, 100.0, "m", "Geofence: largest vertical distance from home; 0: no limit (PX4's GF_MAX_VER_DIST)."),
    _p("FS_GCS_ACTION", int, 1, 0, 1, "", "Ground-station link lost: 1 hold, then land; 0 ignore."),
    _p("FS_GCS_TIMEOUT", float, 10.0, 1.0, 600.0, "s", "No ground-station HEARTBEAT for this long (simulated time) is a lost link."),
    _p("FS_GCS_HOLD_T", float, 20.0, 0.0, 600.0, "s", "After a lost link, hold this long before landing."),
    _p("FS_POS_ACTION", int, 1, 0, 1, "", "Positioning lost: 1 land on the estimator's dead reckoning; 0 ignore."),
    _p("FS_POS_TIMEOUT", float, 0.5, 0.05, 10.0, "s", "No positioning sample for this long is a loss."),
    _p("FS_BAT_ACTION", int, 1, 0, 1, "", "Battery critical: 1 land; 0 ignore."),
    _p("BAT_LOW_V", float, 14.0, 0.0, 60.0, "V", "Pre-arm refuses below this battery voltage (3.5 V per cell)."),
    _p("BAT_CRIT_V", float, 13.6, 0.0, 60.0, "V", "Failsafe lands below this battery voltage (3.4 V per cell)."),
)


class ParamError(ValueError):
    """A refused parameter change; the message says why."""


class ParamRegistry:
    """Current values of every declared parameter, with validation. Indices are stable (declaration order)."""

    def __init__(self, params: Iterable[Param] = PARAMETERS):
        self._params = {p.name: p for p in params}
        if len(self._params) != len(tuple(params)):
            raise ValueError("duplicate parameter name")
        self._values = {p.name: p.default for p in self._params.values()}
        self.version = 0  # bumps on every accepted change, so consumers can rebuild cheaply
        self.armed = False  # set by the flight stack: parameters not marked in_flight are then refused
        self.listeners: list[Callable[[str], None]] = []  # called with the name after every accepted change

    def __len__(self) -> int:
        return len(self._params)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def declaration(self, name: str) -> Param:
        return self._params[name]

    def names(self) -> list[str]:
        return list(self._params)

    def index(self, name: str) -> int:
        return self.names().index(name)

    def set(self, name: str, value: float, in_flight: bool = False) -> float:
        """Set a parameter; raises ParamError and keeps the old value if refused. Returns the new value."""
        if name not in self._params:
            raise ParamError(f"{name}: no such parameter")
        p = self._params[name]
        if (in_flight or self.armed) and not p.in_flight:
            raise ParamError(f"{name}: cannot change while armed or in flight")
        if not math.isfinite(value):
            raise ParamError(f"{name}: {value} is not a finite number")
        if p.kind is int and float(value) != int(value):
            raise ParamError(f"{name}: must be an integer")
        v = p.kind(value)
        if not (p.min <= v <= p.max) or v != v:
            raise ParamError(f"{name}: {value} outside [{p.min}, {p.max}] {p.unit}")
        if v != self._values[name]:
            self._values[name] = v
            self.version += 1
            for listener in self.listeners:
                listener(name)
        return v

    def values(self) -> dict[str, float]:
        return dict(self._values)

    def metadata(self) -> list[dict]:
        """Every declaration as plain data, in index order: what ground stations get (`quadstack params`)."""
        return [{"name": p.name, "type": p.kind.__name__, "default": p.default, "min": p.min, "max": p.max,
                 "unit": p.unit, "in_flight": p.in_flight, "description": p.description}
                for p in self._params.values()]
