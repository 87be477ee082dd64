"""A user's error is one line and exit status 2; a bug in corob says so, keeps its traceback and exits 1."""

from __future__ import annotations

import argparse
import re

import pytest

from corob import cli
from corob.errors import EXIT_BUG, EXIT_USER_ERROR, SetupError, UserError
from corob.evolve import EvolutionError
from corob.model.genome import GenomeError
from corob.presets import PresetError


def test_the_user_error_classes_are_user_errors_and_still_value_errors():
    for cls in (GenomeError, PresetError, EvolutionError, cli.UsageError, SetupError):
        assert issubclass(cls, UserError) and issubclass(cls, ValueError)
    assert issubclass(SetupError, RuntimeError)


def test_a_bad_genome_is_one_line_and_exit_2(capsys):
    rc = cli.main(["evaluate", "--genome", "1,2,3", "--body", "normal"])
    err = capsys.readouterr().err
    assert rc == EXIT_USER_ERROR == 2
    assert err.count("\n") == 1 and err.startswith("corob evaluate: error:") and "32" in err
    assert "Traceback" not in err and "bug" not in err


def test_an_unknown_preset_is_one_line_and_exit_2(capsys):
    rc = cli.main(["evaluate", "--preset", "no-such-preset"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "unknown preset 'no-such-preset'" in err


def _bug(args):
    return {}["a key that is not there"]  # a real KeyError, as a bug in a command would raise


def _plain_value_error(args):
    return int("not a number")  # a ValueError that no check raised on purpose: a bug, not bad input


@pytest.mark.parametrize("func, kind", [(_bug, "KeyError"), (_plain_value_error, "ValueError")])
def test_an_unexpected_exception_is_reported_as_a_bug_with_its_traceback_in_a_log(func, kind, capsys, tmp_path,
                                                                                   monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.delenv("COROB_DEBUG", raising=False)
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    args = argparse.Namespace(command="evaluate", func=func, debug=False)
    rc = cli.dispatch(args)
    err = capsys.readouterr().err
    assert rc == EXIT_BUG == 1
    assert f"corob evaluate: internal error, a bug in corob (not in your input): {kind}" in err
    assert "please report it" in err and "Traceback" not in err
    log = re.search(r"the traceback is in (\S+\.log)", err).group(1)
    assert log.startswith(str(tmp_path))
    text = open(log).read()
    assert "Traceback (most recent call last)" in text and func.__name__ in text


def test_debug_shows_the_traceback_instead(capsys):
    args = argparse.Namespace(command="evaluate", func=_bug, debug=True)
    assert cli.dispatch(args) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "_bug" in err and "the traceback is above" in err


def test_the_parser_takes_debug_before_the_command():
    args = cli.build_parser().parse_args(["--debug", "champions"])
    assert args.debug and args.command == "champions"


def test_the_app_adds_play_through_the_public_hook():
    pytest.importorskip("rerun")
    from app import cli as app_cli

    p = app_cli.build_parser()
    assert p.parse_args(["play", "--headless"]).command == "play"
