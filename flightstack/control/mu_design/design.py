"""One channel's whole design: D-K, NCF reduction, Tustin discretisation, checks; and the shipped data file.

The y controller is the x controller with its attitude inputs and its output negated ((2.74) is (2.73) with
Phi -> -Phi): it is derived, not designed, and checked with the y plant (-m g).
"""

import time
from dataclasses import dataclass, replace

import control as ct
import numpy as np

from flightstack.control.mu_design.dk import dk_iteration
from flightstack.control.mu_design.lti import matrices
from flightstack.control.mu_design.mu_analysis import OMEGA, analyse, reference_floor
from flightstack.control.mu_design.plants import GeneralisedPlant, channel_plant, model_constants
from flightstack.control.mu_design.reduction import ncf_reduce
from flightstack.control.mu_design.weights import ACTUATOR_TAU_S, P_DRAG, P_INERTIA

SAMPLE_TIME_S = 0.01  # the flight stack's control period (seed line 3308)
#: The thesis's reduced orders (seed lines 3002-3004, 3127-3137).
THESIS_ORDER = {"x": 8, "y": 8, "z": 5, "psi": 5}
#: The orders tried first: the thesis's, but Psi at 7 (the on-board runtime's state layout is compiled for these,
#: flightstack/control/mu_onboard.py ORDERS). Psi at order 5 keeps mu < 1 only by residualisation (0.877;
#: truncation 2.25), and that controller departs from the full one by up to 13 dB and 70 deg at 3-4 rad/s (the
#: reference input), where E4 asks 1 dB and 10 deg up to 30 rad/s; at order 7 the match holds.
REDUCED_ORDER = {**THESIS_ORDER, "psi": 7}
#: The NCF reduction's methods in the order tried at each order: the thesis's truncation (seed line 3002) first.
REDUCTION_METHODS = ("truncate", "residualise")
INPUTS = {
    "x": ("r_x", "x", "a_x", "theta", "theta_rate"),
    "y": ("r_y", "y", "a_y", "phi", "phi_rate"),
    "z": ("r_z", "z", "a_z"),
    "psi": ("r_psi", "psi", "psi_rate"),
}
OUTPUT = {"x": "tau_y", "y": "tau_x", "z": "lift_deviation", "psi": "tau_z"}  # N m, N m, N (u' = f - m g), N m
#: The sign flip between x and y: (2.74) is (2.73) with Phi -> -Phi and tau_x -> -tau_x.
Y_INPUT_SIGNS = np.array([1.0, 1.0, 1.0, -1.0, -1.0])
WEIGHT_VARIANT = "neglected dynamics (2.83) high-pass: 1 % at DC, 10 % at high frequency"


@dataclass(frozen=True)
class ChannelDesign:
    channel: str
    gamma: float
    mu_mixed: float
    mu_complex: float
    mu_reduced_mixed: float
    mu_reduced_complex: float
    full: ct.StateSpace
    reduced: ct.StateSpace
    tustin: ct.StateSpace
    hankel_singular_values: np.ndarray
    discrete_spectral_radius: float  # Tustin K_r with the ZOH actuator and vehicle, nominal
    iterations: int
    seconds: float

    def summary(self) -> dict:
        """The JSON line `quadstack design mu` prints."""
        return {"channel": self.channel, "gamma": round(self.gamma, 4), "mu": round(self.mu_mixed, 4),
                "mu_complex": round(self.mu_complex, 4), "mu_reduced": round(self.mu_reduced_mixed, 4),
                "mu_reduced_complex": round(self.mu_reduced_complex, 4), "order_full": self.full.nstates,
                "order_reduced": self.reduced.nstates, "fastest_pole_full": round(fastest_pole(self.full), 2),
                "fastest_pole_reduced": round(fastest_pole(self.reduced), 2),
                "discrete_spectral_radius": round(self.discrete_spectral_radius, 6),
                "iterations": self.iterations, "seconds": round(self.seconds, 2)}


def fastest_pole(sys) -> float:
    """The most negative real part of the poles, rad/s."""
    return float(np.linalg.eigvals(matrices(sys)[0]).real.min())


def discrete_loop_radius(plant: GeneralisedPlant, controller_d) -> float:
    """Spectral radius of the loop of a discrete controller with c2d(P_yu, zoh) at SAMPLE_TIME_S, P_yu the
    minimal u_c -> y_K part of P (actuator and vehicle: the weights' fixed poles would hide the margin)."""
    a, b, c, d = matrices(plant.system)
    physical = ct.minreal(ct.ss(a, b[:, -plant.n_u:], c[-plant.n_y:], d[-plant.n_y:, -plant.n_u:]), verbose=False)
    a, b, c, d = matrices(ct.c2d(physical, SAMPLE_TIME_S, "zoh"))
    ak, bk, ck, dk = matrices(controller_d)
    # u = L (dk c x + ck xk), L = (I - dk d)^-1;  y = c x + d u
    gain = np.linalg.inv(np.eye(plant.n_u) - dk @ d)
    u_x, u_xk = gain @ dk @ c, gain @ ck
    loop = np.block([[a + b @ u_x, b @ u_xk], [bk @ (c + d @ u_x), ak + bk @ d @ u_xk]])
    return float(np.abs(np.linalg.eigvals(loop)).max())


def mirror_to_y(controller) -> ct.StateSpace:
    """K_y(inputs) = -K_x(Y_INPUT_SIGNS * inputs)."""
    a, b, c, d = matrices(controller)
    return ct.ss(a, b * Y_INPUT_SIGNS, -c, -d * Y_INPUT_SIGNS, controller.dt)


def reduce_robustly(plant: GeneralisedPlant, full, order: int, progress) -> tuple[ct.StateSpace, np.ndarray, str]:
    """NCF balanced reduction to `order` states, or to the next order whose complex mu bound with the full P is
    below 1 (the bound covers the mixed one); at each order truncation (the thesis's) first, then residualisation.
    Returns the controller, the factors' Hankel singular values and the method."""
    while True:
        for method in REDUCTION_METHODS:
            reduced, hsv = ncf_reduce(full, order, method)
            mu = analyse(plant, reduced, OMEGA, mixed_bound=False).mu_complex
            if mu < 1.0 or order >= full.nstates:
                return reduced, hsv, method
            progress(f"{plant.channel}: at order {order} by {method} mu is {mu:.4f}")
        order += 1


def _finish(channel, plant, full, gamma, iterations, started, progress) -> ChannelDesign:
    full_mu = analyse(plant, full, OMEGA)
    reduced, hsv, method = reduce_robustly(plant, full, REDUCED_ORDER[channel], progress)
    reduced_mu = analyse(plant, reduced, OMEGA)
    tustin = ct.c2d(reduced, SAMPLE_TIME_S, "tustin")
    radius = discrete_loop_radius(plant, tustin)
    progress(f"{channel}: reduced to {reduced.nstates} states by {method}, mu {reduced_mu.mu_mixed:.4f}, discrete "
             f"loop spectral radius {radius:.6f}")
    return ChannelDesign(channel, gamma, full_mu.mu_mixed, full_mu.mu_complex, reduced_mu.mu_mixed,
                         reduced_mu.mu_complex, full, reduced, tustin, hsv, radius, iterations,
                         time.perf_counter() - started)


def design_channel(channel: str, progress, constants: dict[str, float] | None = None) -> ChannelDesign:
    """D-K iteration, reduction and discretisation of x, z or psi (for y see design_y)."""
    started = time.perf_counter()
    plant = channel_plant(channel, constants)
    progress(f"{channel}: generalised plant of {plant.system.nstates} states, {plant.n_delta} uncertainty blocks")
    floor = reference_floor(plant, OMEGA)
    progress(f"{channel}: no controller has mu below {floor.max():.4f} (at {OMEGA[floor.argmax()]:.3g} rad/s: tracking "
             f"the reference model against the control effort it takes)")
    best = dk_iteration(plant, progress)
    return _finish(channel, plant, best.controller, best.gamma, best.index, started, progress)


def design_y(x: ChannelDesign, progress, constants: dict[str, float] | None = None) -> ChannelDesign:
    """The y channel: the x design mirrored (the sign flip commutes with reduction and Tustin), its reduced
    controller's complex mu bound checked with the y plant against x's."""
    started = time.perf_counter()
    plant = channel_plant("y", constants)
    reduced, tustin = mirror_to_y(x.reduced), mirror_to_y(x.tustin)
    mu = analyse(plant, reduced, OMEGA, mixed_bound=False).mu_complex
    if abs(mu - x.mu_reduced_complex) > 1e-6 * x.mu_reduced_complex:
        raise RuntimeError(f"y's mu bound {mu} is not x's {x.mu_reduced_complex}: the mirror is wrong")
    radius = discrete_loop_radius(plant, tustin)
    progress(f"y: the x controller mirrored, mu (complex) {mu:.4f} with the y plant, discrete loop spectral radius "
             f"{radius:.6f}")
    return replace(x, channel="y", full=mirror_to_y(x.full), reduced=reduced, tustin=tustin,
                   discrete_spectral_radius=radius, seconds=time.perf_counter() - started)


def _matrices_json(sys) -> dict:
    a, b, c, d = matrices(sys)
    return {"a": a.tolist(), "b": b.tolist(), "c": c.tolist(), "d": d.tolist()}


def shipped_data(designs: list[ChannelDesign], constants: dict[str, float] | None = None) -> dict:
    """The contents of flightstack/control/mu_controllers.json."""
    k = model_constants(constants)
    channels = {}
    for design in designs:
        poles = np.linalg.eigvals(matrices(design.reduced)[0])
        channels[design.channel] = {
            **design.summary(),
            "inputs": list(INPUTS[design.channel]), "output": OUTPUT[design.channel],
            "poles_reduced": [[float(p.real), float(p.imag)] for p in sorted(poles, key=lambda p: (p.real, p.imag))],
            "hankel_singular_values": [float(v) for v in design.hankel_singular_values],
            "continuous_full": _matrices_json(design.full),
            "continuous": _matrices_json(design.reduced),
            "tustin": _matrices_json(design.tustin),
        }
    return {
        "description": "mu-synthesis controllers of section 2.5, designed by `quadstack design mu`",
        "sample_time_s": SAMPLE_TIME_S, "discretisation": "tustin", "weight_variant": WEIGHT_VARIANT,
        "actuator_tau_s": ACTUATOR_TAU_S,
        "table_2_4": {"I_x": k["MDL_IXX"], "I_y": k["MDL_IYY"], "I_z": k["MDL_IZZ"], "K_tx": k["MDL_KT_XY"],
                      "K_ty": k["MDL_KT_XY"], "K_tz": k["MDL_KT_Z"], "K_rx": k["MDL_KR_XY"], "K_ry": k["MDL_KR_XY"],
                      "K_rz": k["MDL_KR_Z"], "p_inertia": P_INERTIA, "p_drag": P_DRAG, "mass": k["MDL_MASS"]},
        "channels": channels,
    }
