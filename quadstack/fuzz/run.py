"""`quadstack fuzz`: the long run. In process (the vehicle, the positioning service, or both, N datagrams
each) or against a running vehicle over UDP; a progress line on stderr, then one JSON line: datagrams sent
per kind, rejected per reason, handler errors, invariant violations with the first reproducers (seed, index
in the run, the datagram's hex), wall seconds. `ok` is false on any violation."""

import dataclasses
import sys
import time

from quadstack.fuzz.violations import Findings


def _progress(label: str, total: int, findings: Findings):
    def show(done: int) -> None:
        print(f"\rfuzz {label}: {done}/{total} datagrams, {findings.total} violations", end="", file=sys.stderr,
              flush=True)
    return show


def _findings(findings: Findings, target: str) -> tuple[dict, list]:
    """Violations by invariant and by signature; the first reproducer of each signature."""
    return ({"by_invariant": dict(findings.counts), "by_signature": dict(findings.signatures)},
            [{"target": target, **dataclasses.asdict(v)} for v in findings.first])


def fuzz_vehicle(datagrams: int, seed: int, hang_s: float = 1.0) -> dict:
    from quadstack.fuzz.vehicle_harness import VehicleHarness

    harness = VehicleHarness(seed, hang_s=hang_s)
    r = harness.run(datagrams, _progress("vehicle", datagrams, harness.report.findings))
    print(file=sys.stderr)
    violations, reproducers = _findings(r.findings, "vehicle")
    return {"sent": dict(r.sent), "rejected": dict(r.rejected), "handler_errors": r.handler_errors,
            "take_offs": r.take_offs, "replacements": r.replacements, "signing_resets": r.signing_resets,
            "simulated_s": round(r.simulated_s, 2),
            "slowest_step_ms": round(r.slowest_step_ms, 2), "slowest_input_ms": round(r.slowest_input_ms, 2),
            "violations": violations, "reproducers": reproducers}


def fuzz_positioning(datagrams: int, seed: int, hang_s: float = 1.0) -> dict:
    from quadstack.fuzz.positioning_harness import PositioningHarness

    harness = PositioningHarness(seed, hang_s=hang_s)
    r = harness.run(datagrams, _progress("positioning", datagrams, harness.report.findings))
    print(file=sys.stderr)
    violations, reproducers = _findings(r.findings, "positioning")
    return {"sent": dict(r.sent), "rejected": dict(r.rejected), "rejected_readings": r.rejected_readings,
            "poses": r.poses, "instants": r.instants,
            "replacements": r.replacements, "slowest_tick_ms": round(r.slowest_tick_ms, 2), "violations": violations,
            "reproducers": reproducers}


def fuzz_udp(address: tuple[str, int], datagrams: int, seconds: float, seed: int, system_id: int, rate: float) -> dict:
    from quadstack.fuzz.udp import UdpFuzzer

    fuzzer = UdpFuzzer(address, seed, system_id, rate)
    r = fuzzer.run(datagrams, seconds, _progress(f"udp {address[0]}:{address[1]}", datagrams, fuzzer.report.findings))
    print(file=sys.stderr)
    violations, reproducers = _findings(r.findings, "udp")
    return {"sent": dict(r.sent), "commands": sum(r.commands.values()), "acks": sum(r.acks.values()),
            "heartbeats": r.heartbeats, "vehicle_rejects": r.vehicle_rejects, "violations": violations,
            "reproducers": reproducers}


def summary(seed: int, results: dict, wall_s: float) -> dict:
    """The JSON line: per target its counts, and over all targets the handler errors and the violations."""
    violations = sum(sum(r["violations"]["by_invariant"].values()) for r in results.values())
    return {"seed": seed, "targets": results, "handler_errors": sum(r.get("handler_errors", 0) for r in results.values()),
            "violations": violations, "ok": violations == 0, "wall_seconds": round(wall_s, 1)}


def run(target: str, datagrams: int, seed: int, hang_s: float = 1.0) -> dict:
    start = time.perf_counter()
    results = {}
    if target in ("vehicle", "both"):
        results["vehicle"] = fuzz_vehicle(datagrams, seed, hang_s)
    if target in ("positioning", "both"):
        results["positioning"] = fuzz_positioning(datagrams, seed, hang_s)
    return summary(seed, results, time.perf_counter() - start)
