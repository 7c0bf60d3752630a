"""The hover yaw-step test that separates the yaw coupling from the path: hover at a point (the design note's
(0, 0, 2) by default), step the yaw by 90 deg, and measure how far the vehicle moves horizontally while it turns
(the thesis: a yaw change pushes the mu vehicle off its position; backstepping stays within its hover noise)."""

import math

import numpy as np

from flightstack.mission import ItemKind, MissionItem
from flightstack.params import ParamRegistry
from frames.rotations import euler_from_quat
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle
from sim.dynamics import POS, QUAT

HOVER_POINT = (0.0, 0.0, 2.0)  # m, K_E
YAW_STEP_RAD = math.pi / 2
GROUND_SETTLE_S = 3.0  # s on the floor, disarmed, for the filters
HOVER_SETTLE_S = 30.0  # s from take-off to the step: climbed and settled at the hover point
STEP_WINDOW_TF = 9.0  # the step is watched for this many REF_TF_YAW (the 1/(T s + 1)^3 prefilter is within 1 %
STEP_WINDOW_EXTRA_S = 5.0  # of the step by 8.4 T) plus this, for the position to settle after the turn


def hover_yaw_step(seed: int, registry: ParamRegistry, hover_point=HOVER_POINT) -> dict:
    """Fly the test at hover_point (m, K_E) with the flight stack's parameters `registry` (CTRL_TYPE, REF_TF_YAW,
    MU_XY_FRAME, ...), still air: the largest true horizontal distance (m) from the hover point while the yaw steps and settles, the same
    over the HOVER_SETTLE_S / 3 before the step (the hover's own wander), and the yaw turned (deg, truth)."""
    vehicle = LockstepVehicle(seed, registry)
    stack = vehicle.stack

    def fly(seconds: float) -> tuple[np.ndarray, np.ndarray]:
        xy, yaw = [], []
        for _ in range(round(seconds * 1e9 / CONTROL_PERIOD_NS)):
            vehicle.step()
            xy.append(vehicle.world.state[POS][:2] - hover_point[:2])
            yaw.append(euler_from_quat(vehicle.world.state[QUAT])[2])
        return np.linalg.norm(np.array(xy), axis=1), np.unwrap(np.array(yaw))

    fly(GROUND_SETTLE_S)
    stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0), MissionItem.waypoint(*hover_point, 0.0)])
    settle, before = fly(HOVER_SETTLE_S)
    yaw0 = float(stack.prefilter.state[0, 3])
    stack.start_mission([MissionItem.waypoint(*hover_point, yaw0 + YAW_STEP_RAD)])
    step, yaw = fly(STEP_WINDOW_TF * stack.params["REF_TF_YAW"] + STEP_WINDOW_EXTRA_S)
    return {"displacement_max_m": round(float(step.max()), 6),
            "hover_max_m": round(float(settle[-len(settle) // 3:].max()), 6),
            "yaw_turned_deg": round(math.degrees(np.unwrap([before[-1], *yaw])[-1] - before[-1]), 3)}
