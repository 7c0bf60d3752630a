"""Counters of the MAVLink input a vehicle rejects, by reason, and how it reports them.

Reasons: `corrupt` (a frame that could not be read: bad CRC, bad length or prefix, a truncated frame, a
message id outside the dialect, whose CRC cannot be checked), `not_for_us` (a message addressed to another
system or component), `refused` (a message for us that the vehicle answered with a refusal: a COMMAND_ACK
other than ACCEPTED or IN_PROGRESS, a MISSION_ACK other than ACCEPTED, a PARAM_ERROR) and `handler_errors`
(its handling raised).

SYS_STATUS: PX4 leaves drop_rate_comm, errors_comm and errors_count1..4 at 0 ("TODO: fill in something
useful"); the spec defines errors_comm and drop_rate_comm as packets corrupted on reception and leaves
errors_count1..4 to the autopilot. Here: errors_comm = corrupt frames, drop_rate_comm = their share of all
frames (c%, since boot), errors_count1 = refused, errors_count2 = handler errors, errors_count3 = not for us,
errors_count4 = 0; counts saturate at 65535. While corrupt input or handler failures occur (which no other
message reports), a STATUSTEXT sums up what was rejected since the last summary, at most every
SUMMARY_PERIOD_NS of simulation time; a refusal has its own STATUSTEXT reason, and messages for other systems
are normal on a shared link, so neither calls for a summary on its own.
"""

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

SUMMARY_PERIOD_NS = 5_000_000_000
UINT16_MAX = 0xFFFF
_ACK_OK = {mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS}


def is_refusal(msg) -> bool:
    """A reply that refuses a request: COMMAND_ACK not ACCEPTED / IN_PROGRESS, MISSION_ACK not ACCEPTED, any
    PARAM_ERROR."""
    kind = msg.get_type()
    if kind == "PARAM_ERROR":
        return True
    if kind == "COMMAND_ACK":
        return msg.result not in _ACK_OK
    return kind == "MISSION_ACK" and msg.type != mavlink.MAV_MISSION_ACCEPTED


@dataclass
class RejectCounters:
    """Rejected input of one vehicle since boot, by reason; `frames` counts every frame read or not."""

    corrupt: int = 0
    not_for_us: int = 0
    refused: int = 0
    handler_errors: int = 0
    frames: int = 0
    _reported: tuple = field(default=(0, 0, 0, 0), repr=False)  # the counts at the last summary
    _next_summary_ns: int = field(default=0, repr=False)

    def admit(self, msg, system_id: int, component_id: int) -> bool:
        """Count one parsed message; False when it is corrupt (nothing in it can be handled)."""
        self.frames += 1
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
            self.corrupt += 1
            return False
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        if target_system not in (0, system_id) or target_component not in (0, component_id):
            self.not_for_us += 1
        return True

    def judge_replies(self, replies) -> None:
        """The messages the vehicle sent in answer to one message: one refusal among them counts once."""
        if any(is_refusal(reply) for reply in replies):
            self.refused += 1

    def counts(self) -> tuple[int, int, int, int]:
        return self.corrupt, self.not_for_us, self.refused, self.handler_errors

    def sys_status_fields(self) -> tuple[int, int, int, int, int, int]:
        """SYS_STATUS's drop_rate_comm (c%), errors_comm, errors_count1..4, in the message's order."""
        drop = min(10_000, round(10_000 * self.corrupt / self.frames)) if self.frames else 0
        return (drop, min(self.corrupt, UINT16_MAX), min(self.refused, UINT16_MAX),
                min(self.handler_errors, UINT16_MAX), min(self.not_for_us, UINT16_MAX), 0)

    def summary(self, now_ns: int) -> str | None:
        """What was rejected since the last summary, when corrupt input or a handler failure came meanwhile and
        the last summary is at least SUMMARY_PERIOD_NS old (simulation time); None otherwise."""
        counts = self.counts()
        corrupt, not_for_us, refused, errors = (now - before for now, before in zip(counts, self._reported))
        if corrupt + errors == 0 or now_ns < self._next_summary_ns:
            return None
        self._reported = counts
        self._next_summary_ns = now_ns + SUMMARY_PERIOD_NS
        return f"input rejected: {corrupt} corrupt, {refused} refused, {errors} failed, {not_for_us} not for us"
