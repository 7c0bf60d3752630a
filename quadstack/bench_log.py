"""`quadstack bench log`: what the on-board flight log costs. The pentagon flight (same seed, numba kernels
loaded, no in-memory record) without and with its MCAP log, alternately, best of REPEATS each (wall time on
a shared machine is noisy); the time with the log runs from opening the log until the file is closed
(target: at most 10 % longer)."""

import tempfile
from pathlib import Path

from mcap.reader import make_reader

from logs import topics
from quadstack.lockstep import compile_kernels
from quadstack.pentagon import fly_pentagon

TARGET_OVERHEAD_PCT = 10
REPEATS = 5


def bench_log(seed: int = 1) -> dict:
    compile_kernels()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "pentagon.mcap"
        fly_pentagon(seed, log=path, record=False)  # loads the log's own kernels
        without, with_log = [], []
        for _ in range(REPEATS):
            without.append(fly_pentagon(seed, record=False).wall_seconds)
            with_log.append(fly_pentagon(seed, log=path, record=False).wall_seconds)
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        size = path.stat().st_size
    truth = next(c.id for c in summary.channels.values() if c.topic == topics.TRUTH)
    return {
        "bench": "log",
        "wall_s_without": round(min(without), 3),
        "wall_s_with": round(min(with_log), 3),
        "overhead_pct": round(100.0 * (min(with_log) / min(without) - 1.0), 1),
        "messages": summary.statistics.message_count,
        "bytes": size,
        "steps": summary.statistics.channel_message_counts[truth],  # logged control steps
        "target_overhead_pct": TARGET_OVERHEAD_PCT,
    }
