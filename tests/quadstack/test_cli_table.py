"""The command line as a table (quadstack/cli.py, quadstack/commands/parser.py): every row's module declares its
arguments, a benchmark's --help shows only its own flags, and a subcommand's module is imported only when it is
chosen."""

import subprocess
import sys
from pathlib import Path

import pytest

from quadstack.bench import BENCHMARKS
from quadstack.cli import COMMANDS, build_parser, main

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("argv", [[c.name] for c in COMMANDS] + [["bench", b.name] for b in BENCHMARKS])
def test_every_row_s_module_declares_its_arguments(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--help"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: quadstack {' '.join(argv)}")


def test_a_benchmark_s_help_shows_only_its_flags(capsys):
    for name, own, others in (("sim", "--seconds", ("--minutes", "--poses", "--workers")),
                              ("replay", "--minutes", ("--vehicles", "--poses", "--workers")),
                              ("signing", "--help", ("--vehicles", "--seed", "--seconds"))):
        with pytest.raises(SystemExit):
            main(["bench", name, "--help"])
        text = capsys.readouterr().out
        assert own in text and not any(flag in text for flag in others), text


def test_a_flag_of_another_benchmark_is_refused(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "signing", "--seed", "3"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and len(err.splitlines()) == 1 and "unrecognized arguments: --seed" in err, err


def test_the_defaults_of_each_benchmark():
    parse = build_parser().parse_args
    assert vars(parse(["bench", "sim"])) | {"run": None} == {"command": "bench", "target": "sim", "vehicles": (1,),
                                                            "seconds": 60.0, "seed": 1, "run": None}
    assert parse(["bench", "mavlink"]).vehicles == 25 and parse(["bench", "mavlink"]).seconds == 60.0
    assert parse(["bench", "gcs"]).vehicles == 25 and parse(["bench", "gcs"]).seconds == 10.0
    assert parse(["bench", "formation"]).vehicles == (25,)
    assert parse(["bench", "positioning-service"]).workers == 1


@pytest.mark.e2e
def test_a_subcommand_loads_only_its_own_module():
    """In a fresh interpreter: `quadstack params` (parsed and run) imports neither numpy nor the simulator nor
    any benchmark."""
    script = ("import contextlib, io, sys\nfrom quadstack.cli import main\n"
              "with contextlib.redirect_stdout(io.StringIO()):\n    main(['params'])\n"
              "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'sim', 'quadstack')))")
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, check=True)
    loaded = eval(run.stdout)
    assert "numpy" not in loaded and not any(m.startswith(("sim", "quadstack.bench.")) for m in loaded), loaded
    assert "quadstack.commands.params" in loaded and "quadstack.commands.sitl" not in loaded
