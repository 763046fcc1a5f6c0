"""The ``biaxdem`` command: the solver's subcommands (``solver.cli``) and
``serve``, which comes from here so that the solver never imports the
service.

``biaxdem serve ...`` hands its arguments to ``service.__main__`` (the
options of ``python -m service``); every other subcommand is the solver's.
"""
from __future__ import annotations

import sys

from solver.cli import main as solver_main

from .__main__ import main as serve_main

__all__ = ["main"]

#: the subcommands the service adds: name -> (help line, function(argv) -> exit status)
COMMANDS = {
    "serve": ("start the service (run queue, API and page): [--host H] [--port P] [--data-dir DIR] ...",
              serve_main),
}


def main(argv=None) -> int:
    """Run ``biaxdem`` on ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    return solver_main(argv, commands=COMMANDS)


if __name__ == "__main__":
    sys.exit(main())
