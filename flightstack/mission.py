"""Missions: take-off, waypoints (position and continuous yaw), landing. The pentagon of section 2.6."""

import math
from dataclasses import dataclass
from enum import Enum


class ItemKind(Enum):
    TAKEOFF = "takeoff"
    WAYPOINT = "waypoint"
    LAND = "land"


@dataclass(frozen=True)
class MissionItem:
    kind: ItemKind
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, K_E; TAKEOFF uses only z as a height
    yaw: float = 0.0  # rad, continuous
    tag: int = -1  # caller's label (e.g. the MAVLink mission sequence number) reported when the item is done
    speed: float = math.nan  # m/s to fly the leg to this item; NaN: the default (NAV_WP_SPACING)
    radius: float = math.nan  # m: reached only within this distance, by (2.92a) alone; NaN: (2.92a) or (2.92b)

    @staticmethod
    def waypoint(x, y, z, yaw, tag: int = -1, speed: float = math.nan, radius: float = math.nan) -> "MissionItem":
        return MissionItem(ItemKind.WAYPOINT, (float(x), float(y), float(z)), float(yaw), tag, float(speed),
                           float(radius))


def unwrap_toward(angle: float, reference: float) -> float:
    """angle + 2 pi k closest to reference."""
    return angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))


@dataclass(frozen=True)
class Pentagon:
    """The section 2.6 mission. Defaults fit the default 6 m x 6 m x 4 m room (ARCHITECTURE.md): circumradius 2 m
    (side 2.35 m) centred over the room's origin, 3 m above the floor, 1 m from every wall."""

    centre: tuple[float, float] = (0.0, 0.0)
    circumradius: float = 2.0  # m
    altitude: float = 3.0  # m above the floor
    first_vertex_angle: float = 0.0  # rad, direction of vertex 1 from the centre
    spacing: float = 0.4  # m, largest distance between consecutive waypoints along an edge
    lead_in: int = 5  # waypoints between the take-off point and vertex 1

    def vertices(self) -> list[tuple[float, float, float]]:
        cx, cy = self.centre
        return [
            (
                cx + self.circumradius * math.cos(self.first_vertex_angle + 2.0 * math.pi * k / 5),
                cy + self.circumradius * math.sin(self.first_vertex_angle + 2.0 * math.pi * k / 5),
                self.altitude,
            )
            for k in range(5)
        ]

    def side(self) -> float:
        return 2.0 * self.circumradius * math.sin(math.pi / 5)

    def items(self, takeoff_xy=(0.0, 0.0), takeoff_height: float = 1.0, start_yaw: float = 0.0) -> list[MissionItem]:
        """Take-off, lead-in, the five edges (closing at vertex 1), landing.

        Yaw points along the direction of motion: at every corner (and before the lead-in) the vehicle
        turns on the spot, since a waypoint at the corner carries the next leg's heading and (2.93) holds
        it there until the turn is done. Edges are split into waypoints at most `spacing` apart, so that
        (2.92b) with lambda = 3/4 keeps the motion continuous without cutting corners.
        """
        return [item for item, _ in self._plan(takeoff_xy, takeoff_height, start_yaw)]

    def waypoint_legs(self, takeoff_xy=(0.0, 0.0), takeoff_height: float = 1.0, start_yaw: float = 0.0) -> list[int]:
        """For each WAYPOINT item, the leg it belongs to: 0 the lead-in, 1..5 the pentagon's edges.

        A corner's turn-on-the-spot waypoint belongs to the leg that arrives at the corner.
        """
        return [leg for item, leg in self._plan(takeoff_xy, takeoff_height, start_yaw) if item.kind is ItemKind.WAYPOINT]

    def _plan(self, takeoff_xy, takeoff_height, start_yaw) -> list[tuple[MissionItem, int]]:
        start = (takeoff_xy[0], takeoff_xy[1], takeoff_height)
        verts = self.vertices()
        corners = [start] + verts + [verts[0]]
        plan = [(MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, takeoff_height), start_yaw), -1)]
        yaw = start_yaw
        for leg, (a, b) in enumerate(zip(corners[:-1], corners[1:])):
            heading = unwrap_toward(math.atan2(b[1] - a[1], b[0] - a[0]), yaw)
            plan.append((MissionItem.waypoint(*a, heading), max(leg - 1, 0)))  # turn on the spot
            yaw = heading
            n = self.lead_in + 1 if leg == 0 else max(1, math.ceil(math.dist(a, b) / self.spacing))
            for k in range(1, n + 1):
                t = k / n
                plan.append((MissionItem.waypoint(*(a[i] + t * (b[i] - a[i]) for i in range(3)), yaw), leg))
        plan.append((MissionItem(ItemKind.LAND, corners[-1], yaw), -1))
        return plan

    def edges(self) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
        """The five straight edges, vertex k to vertex k+1."""
        v = self.vertices()
        return [(v[k], v[(k + 1) % 5]) for k in range(5)]
