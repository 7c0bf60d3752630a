"""The SITL's real-time pacing (quadstack/sitl.py Sitl.run) when the machine stalls it: simulated time slows
down, it does not burst through the lost time afterwards. The loop runs on a fake wall clock on which a step
takes no time, so the figures do not depend on how busy the machine is."""

import socket

import pytest

import quadstack.sitl as sitl_module
from quadstack.sitl import MAX_LAG_S, Sitl

SPEED = 4.0
STALL_AT = 100  # step (1 s of simulated time)
STALL_S = 2.0  # wall seconds the step starts late, as a process left unscheduled on a loaded machine
WINDOW_S = 0.5  # wall seconds after the stall over which the simulated time gained is measured


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeClock:
    """time.monotonic and time.sleep for Sitl.run: sleeping advances the clock, nothing else does."""

    def __init__(self):
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


class StallingSitl(Sitl):
    """Step STALL_AT starts STALL_S late on `clock`; (wall s, simulated s) after every step."""

    def __init__(self, clock: FakeClock, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.clock = clock
        self.trace: list[tuple[float, float]] = []

    def step(self) -> None:
        if self.steps == STALL_AT:
            self.clock.now += STALL_S
        super().step()
        self.trace.append((self.clock.now, self.sim_time_s))


def test_a_stalled_sitl_slows_down_instead_of_bursting(tmp_path, monkeypatch):
    """After a 2 s stall at speed 4 (8 s of simulated time owed), the next 0.5 s of wall time bring at most
    speed x (0.5 s + MAX_LAG_S) of simulated time, not the 8 s at once (which would pass between two of a ground
    station's 1 Hz heartbeats); then the loop keeps its speed again."""
    clock = FakeClock()
    monkeypatch.setattr(sitl_module, "time", clock)
    sitl = StallingSitl(clock, 1, speed=SPEED, gcs=["udp:127.0.0.1:9"], base_port=_free_udp_port(), data_dir=tmp_path)
    try:
        sitl.run(duration_s=STALL_AT * 0.01 + 10.0)
    finally:
        sitl.close()
    resumed_wall, resumed_sim = sitl.trace[STALL_AT]
    gained = max(sim for wall, sim in sitl.trace if wall <= resumed_wall + WINDOW_S) - resumed_sim
    print(f"\nsimulated time in the {WINDOW_S} s of wall time after a {STALL_S} s stall at speed {SPEED:g}: "
          f"{gained:.2f} s (bound {SPEED * (WINDOW_S + MAX_LAG_S):.2f} s)")
    assert gained <= SPEED * (WINDOW_S + MAX_LAG_S), gained
    end_wall, end_sim = sitl.trace[-1]
    assert (end_sim - resumed_sim) / (end_wall - resumed_wall) == pytest.approx(SPEED, rel=0.01)
