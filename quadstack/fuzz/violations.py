"""What a fuzz run found: invariant violations, counted by invariant and by signature (the invariant and what
tells one failure from another: the message type, its command, the exception), the first of each distinct
signature kept with what reproduces it (the seed, the datagram's index in the run and its bytes) and the
message it parses to."""

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

MAX_DISTINCT = 64  # signatures whose first reproducer is kept


def message_signature(data: bytes) -> str:
    """The first valid message's type in a MAVLink datagram, with its command for COMMAND_LONG / COMMAND_INT."""
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    try:
        messages = [m for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
    except Exception:
        messages = []
    if not messages:
        return "no valid frame"
    m = messages[0]
    return f"{m.get_type()} {m.command}" if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") else m.get_type()


def describe(data: bytes, limit: int = 300) -> str:
    """The messages a MAVLink datagram parses to, as pymavlink prints them (for a reader of a report)."""
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    try:
        messages = parser.parse_buffer(data) or []
    except Exception as err:
        return f"unparseable: {err!r}"
    text = "; ".join(str(m) for m in messages if m.get_type() != "BAD_DATA") or "no valid frame"
    return text[:limit]


@dataclass
class Violation:
    invariant: str
    seed: int
    index: int  # the datagram's position in the run (the last one fed, for state invariants)
    kind: str  # the datagram's kind
    hex: str
    detail: str
    signature: str = ""  # what tells this failure from others of its invariant


@dataclass
class Findings:
    counts: dict = field(default_factory=dict)  # invariant -> violations
    signatures: dict = field(default_factory=dict)  # "invariant: signature" -> violations
    first: list = field(default_factory=list)  # Violation: the first of each signature, MAX_DISTINCT at most

    def add(self, violation: Violation) -> None:
        self.counts[violation.invariant] = self.counts.get(violation.invariant, 0) + 1
        key = f"{violation.invariant}: {violation.signature}"
        n = self.signatures.get(key, 0)
        if n or len(self.signatures) < MAX_DISTINCT:
            self.signatures[key] = n + 1
        if n == 0 and len(self.first) < MAX_DISTINCT:
            self.first.append(violation)

    @property
    def total(self) -> int:
        return sum(self.counts.values())
