"""``modi`` command line: thin parse -> call -> print. Project errors print as one line, exit 2.

One module per command group registers its subcommands: ``data`` (info, data prepare), ``model``
(train, generate, export, bench), ``encoder`` (train-encoder, eval-encoder and the BVH
applications), ``evaluate`` (train-classifier, eval, directions, eval-clusters).
"""
from __future__ import annotations

import sys

from modi.cli import data, encoder, evaluate, model, retarget
from modi.cli.options import Parser
from modi.errors import ModiError


def build_parser() -> Parser:
    parser = Parser(prog="modi", description="MoDi: unconditional motion synthesis and its tools. "
                    "Every command has --help; generators default to the shipped one.")
    sub = parser.add_subparsers(dest="cmd", required=True, metavar="COMMAND", parser_class=Parser)
    for group in (data, model, encoder, evaluate, retarget):
        group.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad argument (2, one line already printed)
        return int(exc.code or 0)
    try:
        return int(args.func(args) or 0)
    except ModiError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def run() -> None:
    """The ``modi`` program (its console script, and ``python -m modi.cli`` under torchrun): main,
    then the exit, which a torchrun rank takes through ``leave_process``."""
    code = main()
    ranks = sys.modules.get("modi.train.distributed")  # loaded only by the training commands
    if ranks is not None:
        ranks.leave_process(code)
    sys.exit(code)
