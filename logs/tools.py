"""What `quadstack log info | plot | export | params` do with an on-board flight log (logs.topics).

Each function takes a `logs.reader.FlightLog`; files are written only where a directory is passed in.
"""

import csv
import math
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from frames.constants import GRAVITY
from frames.rotations import euler_from_quat
from logs import topics
from logs.figures import write_figures
from logs.reader import FlightLog, LogError


def info(log: FlightLog) -> dict:
    """Duration, topics with message counts and rates, metadata, parameters, the flight's summary, and what a
    damaged file's reading skipped (`damage`: one line, or None)."""
    duration = log.duration_s
    log.load([topics.TRUTH, topics.ESTIMATE, topics.STATUS, topics.PARAMS, topics.LOG])
    per_topic = {topic: {"messages": n, "rate_hz": round(n / duration, 2) if duration > 0 else None}
                 for topic, n in sorted(log.counts.items())}
    t, z = log.column(topics.TRUTH, "position")
    _, est = log.column(topics.ESTIMATE, "position")
    path = est if len(est) else z
    flown = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))) if len(path) > 1 else 0.0
    status_t, status = log.messages(topics.STATUS)
    armed_t = [float(ts) for ts, s in zip(status_t, status) if s["armed"]]
    summary = {
        "steps": log.counts.get(topics.ESTIMATE, 0),
        "armed_s": armed_t[0] if armed_t else None,
        "distance_flown_m": round(flown, 3),
        "max_height_m": round(float(np.max(path[:, 2])), 3) if len(path) else None,
        "modes": list(dict.fromkeys(s["mode"] for s in status)),
        "failsafes": sorted({s["failsafe"] for s in status if s.get("failsafe")}),
        "events": len(log.events()),
    }
    return {"file": str(log.path), "damage": log.damage, "duration_s": round(duration, 3),
            "bytes": log.path.stat().st_size,
            "metadata": log.metadata, "topics": per_topic, "parameters": len(log.params_initial()),
            "parameter_changes": sum(1 for e in log.events() if e.kind == "param"), "summary": summary}


STEP_TOPICS = (topics.TRUTH, topics.ESTIMATE, topics.EKF1, topics.EKF2, topics.REFERENCE, topics.CONTROL)


def _common_steps(log: FlightLog) -> dict[str, np.ndarray]:
    """Per step topic, the indices of its messages at the control steps every step topic has (all of them in a
    whole log; a damaged one may lack some topics' messages at a chunk's edge)."""
    times = [log.messages(topic)[0] for topic in STEP_TOPICS]
    common = times[0]
    for t in times[1:]:
        common = np.intersect1d(common, t)
    return {topic: np.searchsorted(t, common) for topic, t in zip(STEP_TOPICS, times)}


def record_from_log(log: FlightLog) -> dict:
    """The per-step arrays of quadstack.recorder.FlightRecord.arrays(), rebuilt from a log, plus the EKFs'
    innovations: what logs.figures draws. LogError if the log has no control step."""
    log.load([*STEP_TOPICS, topics.STATUS, topics.POSITIONING])
    steps = _common_steps(log)
    if not len(steps[topics.TRUTH]):
        raise LogError(f"{log.damage or log.path}; no control step (truth, estimate, filters, reference and "
                       f"control) to draw")

    def column(topic: str, field: str) -> np.ndarray:
        return log.column(topic, field)[1][steps[topic]]
    t = log.messages(topics.TRUTH)[0][steps[topics.TRUTH]]
    true_pos = column(topics.TRUTH, "position")
    est_pos = column(topics.ESTIMATE, "position")
    ekf1_cov = column(topics.EKF1, "covariance_diagonal")
    ekf2_cov = column(topics.EKF2, "covariance_diagonal")
    filtered = column(topics.REFERENCE, "filtered").reshape(-1, 3, 4)
    target = column(topics.REFERENCE, "target")
    tags = column(topics.REFERENCE, "active_tag")
    references = log.messages(topics.REFERENCE)[1]
    flying = np.array([references[k]["phase"] is not None for k in steps[topics.REFERENCE]], dtype=bool)
    filtered[~flying], target[~flying] = np.nan, np.nan  # no navigator, no reference (as the recorder has it)
    status_t, status = log.messages(topics.STATUS)
    armed_at = np.searchsorted(status_t, t, side="right") - 1
    armed = np.array([status[k]["armed"] if k >= 0 else False for k in armed_at], dtype=bool)
    meas_t, meas_pos = log.column(topics.POSITIONING, "position")
    r = {
        "time": t, "true_pos": true_pos,
        "true_vel": column(topics.TRUTH, "velocity"),
        "true_att": column(topics.TRUTH, "attitude"),
        "est_pos": est_pos,
        "est_vel": column(topics.ESTIMATE, "velocity"),
        "est_att": column(topics.ESTIMATE, "attitude"),
        "est_pos_std": np.sqrt(ekf2_cov[:, 6:9]), "est_att_std": np.sqrt(ekf1_cov[:, 0:3]),
        "est_gyro_bias": column(topics.ESTIMATE, "gyro_bias"),
        "est_accel_bias": column(topics.ESTIMATE, "accel_bias"),
        "ref_pos": filtered[:, 0, :3], "ref_yaw": filtered[:, 0, 3], "target_pos": target[:, :3],
        "lift": column(topics.CONTROL, "lift"),
        "torque": column(topics.CONTROL, "torque"),
        "volts": column(topics.CONTROL, "volts"),
        "rotor_speed": column(topics.TRUTH, "rotor_speeds"),
        "armed": armed, "active_waypoint": tags.astype(int),
        "meas_time": meas_t, "meas_pos": meas_pos, "meas_att": log.column(topics.POSITIONING, "attitude")[1],
        "true_gyro_bias": np.full(3, np.nan), "true_accel_bias": np.full(3, np.nan),  # not in the log
    }
    r["meas_true_pos"] = np.stack([np.interp(meas_t, t, true_pos[:, k]) for k in range(3)], axis=1)
    quats = column(topics.TRUTH, "quaternion")
    nearest = quats[np.clip(np.searchsorted(t, meas_t, side="right") - 1, 0, len(t) - 1)]  # the step before each
    r["meas_true_att"] = np.array([euler_from_quat(q) for q in nearest]).reshape(-1, 3)
    inn_pos = column(topics.EKF2, "innovation")
    inn_att = column(topics.EKF1, "innovation")
    updated = np.all(np.isfinite(inn_pos), axis=1)
    r["innovation_time"], r["innovation_pos"], r["innovation_att"] = t[updated], inn_pos[updated], inn_att[updated]
    return r


def plot(log: FlightLog, out_dir: Path) -> list[Path]:
    """The thesis-style figures (logs.figures) of the log into out_dir."""
    params = log.params_initial()
    _, missions = log.messages(topics.MISSION)
    vertices = np.array([it["position"] for it in missions[-1]["items"] if it["kind"] == "waypoint"]) \
        if missions else None
    hover = params["MDL_MASS"] * GRAVITY if "MDL_MASS" in params else None
    return write_figures(record_from_log(log), out_dir, vertices, hover, log.path.stem)


def _flatten(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, list):
        for k, v in enumerate(value):
            _flatten(f"{prefix}[{k}]", v, out)
    else:
        out[prefix] = value


def export_csv(log: FlightLog, out_dir: Path, progress: Callable[[float], None] = lambda fraction: None) -> list[Path]:
    """One CSV per topic (time_s, then every field flattened: position[0], pose.position.x, ...) into
    out_dir; progress(fraction of messages written)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    total, done, paths = max(sum(log.counts.values()), 1), 0, []
    for topic in sorted(log.counts):
        t, rows = log.messages(topic)
        path = out_dir / (topic.strip("/").replace("/", "_") + ".csv")
        flat = []
        for row in rows:
            f: dict = {}
            _flatten("", row, f)
            flat.append(f)
        columns = list(dict.fromkeys(k for f in flat for k in f))
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time_s", *columns])
            for k, (ts, f) in enumerate(zip(t, flat)):
                w.writerow([f"{ts:.3f}", *(f.get(c, "") for c in columns)])
                if k % 5000 == 0:
                    progress((done + k) / total)
        done += len(rows)
        paths.append(path)
    progress(1.0)
    return paths


class ParamDifference(NamedTuple):
    name: str
    log: float | None
    other: float | None


def param_differences(values: dict[str, float], other: dict[str, float], rel_tol: float = 1e-6) -> list[ParamDifference]:
    """Parameters whose values differ (compared as float32, the wire's precision) or exist on one side."""
    out = []
    for name in sorted(set(values) | set(other)):
        a, b = values.get(name), other.get(name)
        if a is None or b is None or not math.isclose(float(np.float32(a)), float(np.float32(b)), rel_tol=rel_tol,
                                                      abs_tol=1e-9):
            out.append(ParamDifference(name, a, b))
    return out
