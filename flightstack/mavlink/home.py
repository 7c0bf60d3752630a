"""Home as the vehicle advertises it (HOME_POSITION) and counts relative altitudes from."""

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightstack.commander import Commander

#: The frames whose altitudes count from home.
RELATIVE_ALT_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


def home_point(commander: Commander) -> np.ndarray | None:
    """Home (K_E, m): where the vehicle was armed; before the first arming, where it is now."""
    if commander.home is not None:
        return commander.home
    est = commander.stack.estimate
    return None if est is None else est.position


def home_height(commander: Commander) -> float:
    """Height (m) that relative altitudes count from: the home HOME_POSITION advertises."""
    home = home_point(commander)
    return 0.0 if home is None else float(home[2])
