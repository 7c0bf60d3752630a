"""The mission stream: MISSION_CURRENT."""

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as M

from flightstack.commander import Mode

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint


def mission_current(ep: "VehicleEndpoint"):
    """MISSION_CURRENT with the execution state MAVSDK's is_mission_finished reads."""
    m = ep.missions
    if not m.items:
        m.execution_state = M.MISSION_STATE_NO_MISSION
    elif ep.commander.mission_finished:
        m.execution_state = M.MISSION_STATE_COMPLETE
    elif ep.commander.mode is Mode.MISSION:
        m.execution_state = M.MISSION_STATE_ACTIVE
    else:
        m.execution_state = M.MISSION_STATE_NOT_STARTED if m.current == 0 else M.MISSION_STATE_PAUSED
    m.mission_mode = 1 if ep.commander.mode is Mode.MISSION else 0
    return m.mission_current_msg()
