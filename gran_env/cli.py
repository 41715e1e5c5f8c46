"""The ``gran-env`` command: the package's command-line tools under one name.

Subcommands (each takes ``--help`` for its own options)::

    gran-env demo     # the scripted excavator for one episode, with an MP4 of it (python -m gran_env)
    gran-env bench    # env steps per second while the scripted excavator digs, as JSON (python -m gran_env.bench)

Training is an example script, not part of the package: ``python examples/train_ppo.py --help``
in a checkout or the source distribution.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Subcommand name -> (module whose ``main(argv)`` runs it, one-line summary).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("gran_env.__main__", "run the scripted excavator for one episode (with the video extra, an MP4 of it)"),
    "bench": ("gran_env.bench", "time env steps under the scripted or random policy, report them as JSON"),
}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="gran-env", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, summary) in COMMANDS.items():
        # the subcommand's own parser handles its options and --help
        sub.add_parser(name, help=summary, add_help=False)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: parse the subcommand and hand the rest to its ``main``."""
    ap = _parser()
    args, rest = ap.parse_known_args(sys.argv[1:] if argv is None else argv)
    module, _ = COMMANDS[args.command]
    run = importlib.import_module(module).main  # imported only now: numba and gymnasium load slowly
    saved = sys.argv
    sys.argv = [f"{ap.prog} {args.command}", *rest]  # the subcommand's usage line names it
    try:
        return run(rest)
    finally:
        sys.argv = saved


if __name__ == "__main__":
    raise SystemExit(main())
