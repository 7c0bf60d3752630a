"""COMMAND_LONG with COMMAND_ACK tracking for one vehicle: re-sent after 0.5 s (confirmation counter
raised), at most 3 times, as MAVSDK does; the result (or a time-out) goes to the caller's callback.

COMMAND_ACK names only the command, so one command of each id is in flight at a time; another of the same
id (e.g. SET_MESSAGE_INTERVAL for a second message) waits in a queue until the first is answered."""

from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as M

RESULTS = {M.MAV_RESULT_ACCEPTED: "accepted", M.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
           M.MAV_RESULT_DENIED: "denied", M.MAV_RESULT_UNSUPPORTED: "unsupported", M.MAV_RESULT_FAILED: "failed",
           M.MAV_RESULT_IN_PROGRESS: "in progress"}
RETRY_S = 0.5
MAX_RETRIES = 3


@dataclass
class PendingCommand:
    command: int
    params: tuple
    sent_s: float
    done: Callable[[int | None, str], None] | None
    confirmation: int = 0


class CommandClient:
    def __init__(self, mav: M.MAVLink, send: Callable, system_id: int, component_id: int = 1):
        self.mav, self.send, self.system_id, self.component_id = mav, send, system_id, component_id
        self.pending: dict[int, PendingCommand] = {}
        self.queued: list[PendingCommand] = []

    def command(self, command: int, params, now_s: float, done: Callable[[int | None, str], None] | None = None):
        """Send a command (7 params); done(result or None on time-out, text) when it is answered."""
        p = PendingCommand(command, tuple(float(x) for x in params) + (0.0,) * (7 - len(params)), now_s, done)
        if command in self.pending:
            self.queued.append(p)
        else:
            self._start(p, now_s)

    def _start(self, p: PendingCommand, now_s: float) -> None:
        p.sent_s = now_s
        self.pending[p.command] = p
        self._send(p)

    def _finished(self, command: int, now_s: float) -> None:
        """Start the next queued command of this id, if any."""
        for k, p in enumerate(self.queued):
            if p.command == command:
                del self.queued[k]
                self._start(p, now_s)
                return

    def _send(self, p: PendingCommand) -> None:
        self.send(self.mav.command_long_encode(self.system_id, self.component_id, p.command, p.confirmation, *p.params))

    def handle(self, msg, now_s: float) -> bool:
        if msg.get_type() != "COMMAND_ACK":
            return False
        p = self.pending.pop(msg.command, None)
        if p is not None:
            if p.done:
                p.done(msg.result, RESULTS.get(msg.result, str(msg.result)))
            self._finished(msg.command, now_s)
        return True

    def tick(self, now_s: float) -> None:
        for p in list(self.pending.values()):
            if now_s - p.sent_s > RETRY_S:
                if p.confirmation >= MAX_RETRIES:
                    del self.pending[p.command]
                    if p.done:
                        p.done(None, "no answer")
                    self._finished(p.command, now_s)
                else:
                    p.confirmation += 1
                    p.sent_s = now_s
                    self._send(p)
