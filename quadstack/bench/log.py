"""`quadstack bench log`: what the on-board flight log costs. The pentagon flight (same seed, numba kernels
loaded, the log's writer process started, no in-memory record) without and with its MCAP log, alternately,
REPEATS times each; the time with the log runs from opening the log until the file is complete (target: at
most 10 % longer).

Wall time on this shared machine only ever gains from noise (other work, the host), so each configuration's
cost is estimated by its fastest run, as `timeit` does: `overhead_pct` compares the two minima. The median of
the runs' pairwise ratios, `overhead_pct_median_pair`, is reported beside it as the typical single run."""

import json
import statistics
import tempfile
from pathlib import Path

from mcap.reader import make_reader

from logs import topics
from quadstack.lockstep import compile_kernels
from quadstack.pentagon import fly_pentagon

TARGET_OVERHEAD_PCT = 10
REPEATS = 15  # pairs: on this shared VM a pentagon flight's wall time varies by +-30 ms from run to run


def measure(seed: int = 1, repeats: int = REPEATS) -> dict:
    compile_kernels()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "pentagon.mcap"
        fly_pentagon(seed, log=path, record=False)  # loads the log's own kernels
        without, with_log = [], []
        for _ in range(repeats):
            without.append(fly_pentagon(seed, record=False).wall_seconds)
            with_log.append(fly_pentagon(seed, log=path, record=False).wall_seconds)
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        size = path.stat().st_size
    truth = next(c.id for c in summary.channels.values() if c.topic == topics.TRUTH)
    overhead = 100.0 * (min(with_log) / min(without) - 1.0)
    pairs = statistics.median(w / n for n, w in zip(without, with_log))
    return {
        "bench": "log",
        "repeats": repeats,
        "wall_s_without": round(min(without), 3),
        "wall_s_with": round(min(with_log), 3),
        "overhead_pct": round(overhead, 1),
        "overhead_pct_median_pair": round(100.0 * (pairs - 1.0), 1),
        "messages": summary.statistics.message_count,
        "bytes": size,
        "steps": summary.statistics.channel_message_counts[truth],  # logged control steps
        "target_overhead_pct": TARGET_OVERHEAD_PCT,
        "met": overhead <= TARGET_OVERHEAD_PCT,
    }


def add_arguments(parser) -> None:
    parser.add_argument("--seed", type=int, default=1, help="seed of the flight (default 1)")


def run(args) -> int:
    print(json.dumps(measure(args.seed)))
    return 0
