"""The ``corob`` console command: the core's subcommands plus the app's ``play``.

The core library's CLI (``corob.cli``) never imports the app; this entry point adds the
app's commands to it, so ``corob play`` and ``corob evaluate`` are one command line.
"""

from __future__ import annotations

import sys

from corob import cli as core_cli

__all__ = ["main"]


def build_parser():
    from app import play

    parser = core_cli.build_parser()
    sub = next(a for a in parser._subparsers._group_actions if a.dest == "command")  # noqa: SLF001 (argparse API)
    play.add_parser(sub)
    return parser


def main(argv=None) -> int:
    from app.play import PlayError

    parser = build_parser()
    args = parser.parse_args(argv)
    return core_cli.dispatch(args, extra_errors=(PlayError,))


if __name__ == "__main__":
    sys.exit(main())
