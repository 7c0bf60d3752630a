"""D-K iteration: validated K-steps on D-scaled plants, the iteration of the smallest mu bound kept.

The D scales and the selection use the all-complex bound (the mixed one, computed for the result, is within
1 % of it on these plants and costs as much again); gamma is not monotone with fitted scales.
"""

import sys
from dataclasses import dataclass

import control as ct

from flightstack.control.mu_design.hinf import hinf_synthesis
from flightstack.control.mu_design.mu_analysis import OMEGA, MuAnalysis, analyse
from flightstack.control.mu_design.plants import GeneralisedPlant
from flightstack.control.mu_design.scales import fit_scales, scaled_plant

#: A coarser grid for the iterations' D scales (the final analysis uses OMEGA, 161 points).
ITERATION_OMEGA = OMEGA[::2]
MAX_ITERATIONS = 10
GAMMA_PROGRESS = 0.01


@dataclass(frozen=True)
class Iteration:
    index: int
    gamma: float  # validated ||D F_l(P, K) D^-1||_inf of the K-step
    controller: ct.StateSpace
    analysis: MuAnalysis
    scale_order: int


def dk_iteration(plant: GeneralisedPlant, progress=None, max_iterations: int = MAX_ITERATIONS) -> Iteration:
    """Iterate until gamma improves by less than 1 %; the iteration of smallest complex mu bound."""
    say = progress or (lambda text: print(text, file=sys.stderr, flush=True))
    synthesis = hinf_synthesis(plant.system, plant.n_y, plant.n_u)
    current = Iteration(0, synthesis.gamma, synthesis.controller, analyse(plant, synthesis.controller,
                                                                          ITERATION_OMEGA, False), 0)
    history = [current]
    say(_line(plant, current))
    for index in range(1, max_iterations + 1):
        scales = fit_scales(plant, current.controller, current.analysis)
        order = len(scales[0].den[0][0]) - 1
        synthesis = hinf_synthesis(scaled_plant(plant, scales), plant.n_y, plant.n_u)
        step = Iteration(index, synthesis.gamma, synthesis.controller,
                         analyse(plant, synthesis.controller, ITERATION_OMEGA, False), order)
        history.append(step)
        say(_line(plant, step))
        improved = step.gamma < current.gamma * (1.0 - GAMMA_PROGRESS)
        current = step
        if not improved:
            break
    return min(history, key=lambda it: it.analysis.mu_complex)


def _line(plant: GeneralisedPlant, it: Iteration) -> str:
    return (f"{plant.channel}: D-K {it.index}: gamma {it.gamma:.4f}, mu (complex) {it.analysis.mu_complex:.4f}, "
            f"K order {it.controller.nstates}, D order {it.scale_order}")
