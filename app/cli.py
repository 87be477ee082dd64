"""The ``corob`` console command: the core's subcommands plus the app's ``play`` and ``onsets``.

The core library's CLI (``corob.cli``) never imports the app; this entry point adds the
app's commands to it, so ``corob play`` and ``corob evaluate`` are one command line.
"""

from __future__ import annotations

import sys

from corob import cli as core_cli

__all__ = ["main"]


def _run_duet(args) -> int:
    from .duet import run

    return run(args)


def build_parser():
    from . import duet_cli, onsets_cli, play

    return core_cli.build_parser(extra_commands=(play.add_parser, onsets_cli.add_parser,
                                                 lambda sub: duet_cli.add_parser(sub, _run_duet)))


def main(argv=None) -> int:
    # The app's input errors (PlayError, AudioError, KeyboardInputError) are corob.errors.UserErrors.
    return core_cli.dispatch(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
