"""`quadstack fly pentagon --log FILE`: the same metrics as without the log, and one complete MCAP file."""

import json

from mcap.reader import make_reader

from logs import topics
from quadstack.cli import build_parser, main
from quadstack.pentagon import fly_pentagon, metrics

WALL_FIELDS = {"wall_seconds", "realtime_factor"}


def test_logging_leaves_the_metrics_unchanged_and_logs_every_step(tmp_path, capsys):
    path = tmp_path / "pentagon.mcap"
    assert main(["fly", "pentagon", "--seed", "4", "--log", str(path)]) == 0
    logged = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    plain = metrics(fly_pentagon(4))
    assert {k: v for k, v in logged.items() if k not in WALL_FIELDS} == {
        k: v for k, v in plain.items() if k not in WALL_FIELDS}
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    steps = round(plain["sim_seconds"] * 100)
    assert all(counts[topic] == counts[topics.TRUTH] for topic in topics.PER_STEP)
    assert steps - 2 <= counts[topics.TRUTH] <= steps  # from the first positioning sample on
    assert counts[topics.TF] == 2 * counts[topics.TRUTH] and counts[topics.MISSION] == 1


def test_bench_log_is_a_bench_target():
    args = build_parser().parse_args(["bench", "log", "--seed", "2"])
    assert args.target == "log" and args.seed == 2
