"""Generalised plants P of Fig. 2.5 per channel, from the parameter registry and the weights.

Inputs  [w_Delta; w; u_c] with w = [r; normalised disturbances; normalised noises];
outputs [z_Delta; e; y_K] with e = [W_ref (pos - M_ref r); W_u u_c; (W_Theta Theta)] and
y_K = [r; pos; acc; (angle; rate)] plus weighted noise. Linearised about hover (2.72)-(2.76), SI units.
Uncertainty enters as (2.78)-(2.83): real relative parameters normalised to [-1, 1], complex neglected dynamics.
"""

from dataclasses import dataclass, replace

import control as ct
import numpy as np

from flightstack.control.mu_design.weights import (
    P_DRAG,
    P_INERTIA,
    ChannelWeights,
    noise_shape,
    planar_weights,
    vertical_weights,
    yaw_weights,
)
from flightstack.params import PARAMETERS

GRAVITY = 9.81  # m/s^2, as flightstack/control/backstepping.py
CHANNELS = ("x", "y", "z", "psi")


@dataclass(frozen=True)
class GeneralisedPlant:
    """P with its partition; real_blocks[i] tells whether uncertainty block i (1 x 1) is real."""

    channel: str
    system: ct.StateSpace
    real_blocks: tuple[bool, ...]
    n_w: int
    n_e: int
    n_y: int
    n_u: int
    weights: ChannelWeights

    @property
    def n_delta(self) -> int:
        return len(self.real_blocks)


def model_constants(values: dict[str, float] | None = None) -> dict[str, float]:
    """The registry's on-board model (Table 2.6, Table 2.4's nominal values) by registry name."""
    constants = {p.name: float(p.default) for p in PARAMETERS if p.name.startswith("MDL_")}
    constants.update(values or {})
    return constants


def _ss(system, inputs, outputs, name):
    return ct.ss(system, inputs=inputs, outputs=outputs, name=name)


def _gain(k, inp, out, name):
    return ct.ss([], [], [], [[k]], inputs=inp, outputs=out, name=name)


def _rotational_stage(inertia, drag, name, prefix):
    """Theta'' = F_u(M_1/I) (1 + W_n delta) (T + d - F_u(M_K) Theta'), states (angle, rate).

    Inputs (act, dist, w_I, w_K, w_n); outputs (z_I, z_K, T_pre, acc, rate, angle).
    """
    a = [[0.0, 1.0], [0.0, -drag / inertia]]
    # T_pre = act + dist - (drag rate + p w_K), z_K = drag rate (2.80) ; acc = -p w_I + (T_pre + w_n) / I
    b = [[0, 0, 0, 0, 0], [1 / inertia, 1 / inertia, -P_INERTIA, -P_DRAG / inertia, 1 / inertia]]
    c = [[0, -drag / inertia], [0, drag], [0, -drag], [0, -drag / inertia], [0, 1], [1, 0]]
    d = [[1 / inertia, 1 / inertia, -P_INERTIA, -P_DRAG / inertia, 1 / inertia],
         [0, 0, 0, 0, 0],
         [1, 1, 0, -P_DRAG, 0],
         [1 / inertia, 1 / inertia, -P_INERTIA, -P_DRAG / inertia, 1 / inertia],
         [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]]
    ins = [f"{prefix}{s}" for s in ("act", "dist", "w_I", "w_K", "w_n")]
    outs = [f"{prefix}{s}" for s in ("z_I", "z_K", "pre", "acc", "rate", "angle")]
    return ct.ss(a, b, c, d, inputs=ins, outputs=outs, name=name)


def _translational_stage(mass, drag, name, prefix):
    """m x'' = (1 + W_n delta) (F + d - F_u(M_K) x'), states (pos, vel); mass certain (Table 2.4).

    Inputs (act, dist, w_K, w_n); outputs (z_K, F_pre, acc, pos).
    """
    a = [[0.0, 1.0], [0.0, -drag / mass]]
    b = [[0, 0, 0, 0], [1 / mass, 1 / mass, -P_DRAG / mass, 1 / mass]]
    c = [[0, drag], [0, -drag], [0, -drag / mass], [1, 0]]
    d = [[0, 0, 0, 0], [1, 1, -P_DRAG, 0], [1 / mass, 1 / mass, -P_DRAG / mass, 1 / mass], [0, 0, 0, 0]]
    ins = [f"{prefix}{s}" for s in ("act", "dist", "w_K", "w_n")]
    outs = [f"{prefix}{s}" for s in ("z_K", "pre", "acc", "pos")]
    return ct.ss(a, b, c, d, inputs=ins, outputs=outs, name=name)


def _assemble(channel, weights, blocks, delta_in, delta_out, real_blocks, dist_targets, meas, angle_signal):
    """Close the named blocks into P; meas are the measured signals after r (noise added in order)."""
    n_d, n_n = len(weights.disturbance), len(weights.noise_levels)
    blocks = list(blocks)
    blocks.append(_ss(weights.actuator, "u_c", "act", "W_a"))
    for i, (wd, target) in enumerate(zip(weights.disturbance, dist_targets)):
        blocks.append(_ss(wd, f"w_d{i}", target, f"W_d{i}"))
    y_names = ["y_r"]
    for i, (level, signal) in enumerate(zip(weights.noise_levels, meas)):
        blocks.append(_ss(level * noise_shape(), f"w_n{i}", f"nw{i}", f"W_n{i}"))
        blocks.append(ct.summing_junction([signal, f"nw{i}"], f"y{i}", name=f"sum_y{i}"))
        y_names.append(f"y{i}")
    blocks.append(_gain(1.0, "r", "y_r", "r_pass"))
    blocks.append(_ss(weights.reference_model, "r", "r_m", "M_ref"))
    blocks.append(ct.summing_junction(["pos", "-r_m"], "track", name="sum_track"))
    blocks.append(_ss(weights.reference_error, "track", "e_ref", "W_ref"))
    blocks.append(_ss(weights.control, "u_c", "e_u", "W_u"))
    e_names = ["e_ref", "e_u"]
    if weights.angle is not None:
        blocks.append(_gain(weights.angle, angle_signal, "e_angle", "W_angle"))
        e_names.append("e_angle")
    w_names = ["r"] + [f"w_d{i}" for i in range(n_d)] + [f"w_n{i}" for i in range(n_n)]
    system = ct.interconnect(blocks, inplist=delta_in + w_names + ["u_c"], outlist=delta_out + e_names + y_names,
                             check_unused=False, name=f"P_{channel}")
    system = ct.ss(system.A, system.B, system.C, system.D)
    return GeneralisedPlant(channel, system, tuple(real_blocks), len(w_names), len(e_names), len(y_names), 1,
                            weights)


def _with_actuator(weights: ChannelWeights, actuator) -> ChannelWeights:
    return weights if actuator is None else replace(weights, actuator=actuator)


def planar_plant(channel: str = "x", constants: dict[str, float] | None = None, actuator=None) -> GeneralisedPlant:
    """x (tau_y -> Theta -> x, (2.73)) or y (tau_x -> Phi -> y with -m g, (2.74)); 20 states.

    Blocks: real 1/I, K_r, K_t; complex torque and force neglected dynamics. Measurements (pos, acc, angle, rate).
    """
    k = model_constants(constants)
    inertia = k["MDL_IYY"] if channel == "x" else k["MDL_IXX"]
    sign = 1.0 if channel == "x" else -1.0
    weights = _with_actuator(planar_weights(), actuator)
    rot = _rotational_stage(inertia, k["MDL_KR_XY"], "rot", "r_")
    tra = _translational_stage(k["MDL_MASS"], k["MDL_KT_XY"], "tra", "t_")
    blocks = [
        rot, tra,
        _gain(sign * k["MDL_MASS"] * GRAVITY, "r_angle", "t_act", "tilt"),
        _gain(1.0, "act", "r_act", "act_pass"),
        _gain(1.0, "t_pos", "pos", "pos_pass"),
        _ss(weights.torque_neglected, "r_pre", "z_tn", "W_tn"),
        _ss(weights.force_neglected, "t_pre", "z_fn", "W_fn"),
    ]
    return _assemble(channel, weights, blocks,
                     ["r_w_I", "r_w_K", "t_w_K", "r_w_n", "t_w_n"], ["r_z_I", "r_z_K", "t_z_K", "z_tn", "z_fn"],
                     (True, True, True, False, False), ["r_dist", "t_dist"],
                     ["pos", "t_acc", "r_angle", "r_rate"], "r_angle")


def vertical_plant(constants: dict[str, float] | None = None, actuator=None) -> GeneralisedPlant:
    """z, (2.75): u' -> z; blocks real K_tz, complex force neglected dynamics; measurements (z, a_z); 12 states."""
    k = model_constants(constants)
    weights = _with_actuator(vertical_weights(), actuator)
    tra = _translational_stage(k["MDL_MASS"], k["MDL_KT_Z"], "tra", "t_")
    blocks = [tra, _gain(1.0, "act", "t_act", "act_pass"), _gain(1.0, "t_pos", "pos", "pos_pass"),
              _ss(weights.force_neglected, "t_pre", "z_fn", "W_fn")]
    return _assemble("z", weights, blocks, ["t_w_K", "t_w_n"], ["t_z_K", "z_fn"], (True, False), ["t_dist"],
                     ["pos", "t_acc"], None)


def yaw_plant(constants: dict[str, float] | None = None, actuator=None) -> GeneralisedPlant:
    """Psi, (2.76): tau_z -> Psi; blocks real 1/I_z, K_rz, complex torque neglected dynamics; 12 states."""
    k = model_constants(constants)
    weights = _with_actuator(yaw_weights(), actuator)
    rot = _rotational_stage(k["MDL_IZZ"], k["MDL_KR_Z"], "rot", "r_")
    blocks = [rot, _gain(1.0, "act", "r_act", "act_pass"), _gain(1.0, "r_angle", "pos", "pos_pass"),
              _ss(weights.torque_neglected, "r_pre", "z_tn", "W_tn")]
    return _assemble("psi", weights, blocks, ["r_w_I", "r_w_K", "r_w_n"], ["r_z_I", "r_z_K", "z_tn"],
                     (True, True, False), ["r_dist"], ["pos", "r_rate"], None)


def channel_plant(channel: str, constants: dict[str, float] | None = None, actuator=None) -> GeneralisedPlant:
    """The generalised plant of one of CHANNELS; actuator (a SISO system) replaces W_a (2.85) if given."""
    if channel in ("x", "y"):
        return planar_plant(channel, constants, actuator)
    if channel == "z":
        return vertical_plant(constants, actuator)
    if channel == "psi":
        return yaw_plant(constants, actuator)
    raise ValueError(f"unknown channel {channel!r}; one of {', '.join(CHANNELS)}")


def nominal_model(channel: str, constants: dict[str, float] | None = None) -> ct.TransferFunction:
    """(2.73)-(2.76): the nominal SISO plant from the channel's physical input (tau or u') to its position."""
    k = model_constants(constants)
    s = ct.tf("s")
    if channel in ("x", "y"):
        inertia = k["MDL_IYY"] if channel == "x" else k["MDL_IXX"]
        sign = 1.0 if channel == "x" else -1.0
        return (sign * k["MDL_MASS"] * GRAVITY / ((k["MDL_MASS"] * s + k["MDL_KT_XY"]) * s)
                / ((inertia * s + k["MDL_KR_XY"]) * s))
    if channel == "z":
        return 1 / ((k["MDL_MASS"] * s + k["MDL_KT_Z"]) * s)
    return 1 / ((k["MDL_IZZ"] * s + k["MDL_KR_Z"]) * s)


def state_count(plant: GeneralisedPlant) -> int:
    return int(np.asarray(plant.system.A).shape[0])
