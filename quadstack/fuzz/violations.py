"""What a fuzz run found: invariant violations, counted by invariant, the first few kept with what reproduces
them (the seed, the datagram's index in the run and its bytes) and the message it parses to."""

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

KEEP = 8  # reproducers kept per invariant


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


@dataclass
class Findings:
    counts: dict = field(default_factory=dict)  # invariant -> violations
    first: list = field(default_factory=list)  # Violation, at most KEEP per invariant

    def add(self, violation: Violation) -> None:
        n = self.counts.get(violation.invariant, 0)
        self.counts[violation.invariant] = n + 1
        if n < KEEP:
            self.first.append(violation)

    @property
    def total(self) -> int:
        return sum(self.counts.values())
