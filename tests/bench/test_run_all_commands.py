"""`make bench` cannot rot silently: every command line bench/run_all.py builds (the default
one of each bench script, and the re-measure command of each JSON in bench/out) is accepted by
that script's own argument parser, and the default run of each script writes a JSON that
bench/out holds (the name the docs cite).

Each script is run in this process up to its ``parse_args`` (``runpy``, the parser's result
captured, nothing measured), so a renamed option, a new required argument or a default that no
longer parses fails here in seconds instead of an hour into ``make bench``.
"""

from __future__ import annotations

import argparse
import json
import runpy
import sys
from pathlib import Path

import pytest

from bench import run_all

BENCH = Path(run_all.__file__).resolve().parent
SCRIPTS = sorted(p.stem for p in BENCH.glob("bench_*.py"))


class _Parsed(Exception):
    def __init__(self, namespace: argparse.Namespace):
        self.namespace = namespace


def parse(script: str, argv: list[str], monkeypatch) -> argparse.Namespace:
    """``bench/<script>.py``'s arguments parsed by its own parser (its ``main`` stops there);
    a parser error raises SystemExit as on the command line."""
    parse_args = argparse.ArgumentParser.parse_args

    def stop(self, args=None, namespace=None):
        raise _Parsed(parse_args(self, args, namespace))

    with monkeypatch.context() as m:
        m.setattr(argparse.ArgumentParser, "parse_args", stop)
        m.setattr(sys, "argv", [str(BENCH / f"{script}.py"), *argv])
        m.setattr(sys, "path", [str(BENCH), *sys.path])  # as `python bench/X.py` has it (and restored)
        try:
            runpy.run_path(str(BENCH / f"{script}.py"), run_name="__main__")
        except _Parsed as parsed:
            return parsed.namespace
    raise AssertionError(f"bench/{script}.py returned without parsing its arguments")


def test_the_probe_catches_an_argument_a_script_does_not_take(monkeypatch, capsys):
    # the control: the same probe on a command line the parser must refuse
    with pytest.raises(SystemExit):
        parse("bench_track", ["--no-such-option"], monkeypatch)
    assert "unrecognized arguments: --no-such-option" in capsys.readouterr().err


@pytest.mark.parametrize("script", SCRIPTS)
def test_make_bench_command_line_parses(script, monkeypatch):
    argv = run_all.command_line(script)
    args = parse(script, argv, monkeypatch)
    if hasattr(args, "source"):  # the bench_realmotion family: the built-in dancer, 60 frames
        assert (args.source, args.frames) == ("dancer", 60)
    if script in run_all.REALDATA_SETS:  # with --realdata ROOT the set's folder comes first
        args = parse(script, run_all.command_line(script, realdata="/data"), monkeypatch)
        assert vars(args)["data"] == f"/data/{run_all.REALDATA_SETS[script]}"


def test_make_bench_writes_the_json_names_bench_out_holds():
    # the docs cite bench/out/<name>.json; make bench must rewrite those files, not new names
    missing = [(s, n) for s in SCRIPTS
               if not (run_all.OUT / f"{(n := run_all.out_name(s, run_all.command_line(s)))}.json").is_file()]
    assert not missing, f"make bench would write JSON that bench/out does not hold: {missing}"
    assert run_all.out_name("bench_realmotion", run_all.command_line("bench_realmotion")) == \
        "bench_realmotion_dancer_given"


@pytest.mark.parametrize("name", sorted(p.stem for p in run_all.OUT.glob("*.json")))
def test_every_remeasure_command_parses(name, monkeypatch):
    result = json.loads((run_all.OUT / f"{name}.json").read_text())
    script, argv, note = run_all.recorded_command(name, result, SCRIPTS)
    if argv is None:  # what cannot be regenerated says why
        assert note
        return
    parse(script, argv, monkeypatch)
    # and run_all would store the run under this JSON's name
    assert run_all.out_name(script, argv) == name or (script == name and not note.startswith("history"))
