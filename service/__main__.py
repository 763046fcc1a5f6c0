"""``python -m service`` / ``biaxdem serve``: run the service with uvicorn.

Every option has a ``BIAXDEM_*`` environment variable (see
``service.settings``); options win over the environment.  The token is read
from ``BIAXDEM_TOKEN`` only, never from the command line (it would show in
the process list).
"""
from __future__ import annotations

import argparse
import logging
import sys

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="biaxdem serve", description="Serve the run queue, the REST API and the page.")
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1; others need BIAXDEM_TOKEN)")
    p.add_argument("--port", type=int, default=None, help="bind port (default 8000)")
    p.add_argument("--data-dir", default=None, help="store and results directory (default ~/.local/share/biaxdem)")
    p.add_argument("--workers-per-run", type=int, default=None,
                   help="local worker processes per run (0: in the run's process; default one per core)")
    p.add_argument("--max-parallel-runs", type=int, default=None, help="runs executing at once (default 1)")
    p.add_argument("--dask", dest="dask_address", default=None,
                   help="address of an existing Dask scheduler for the realizations (tcp://host:8786)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    return p


def main(argv=None) -> int:
    """Parse ``argv``, check the settings, serve until interrupted; returns the exit status."""
    args = _parser().parse_args(argv)
    from pydantic import ValidationError

    from .settings import Settings

    try:
        settings = Settings.from_env(host=args.host, port=args.port, data_dir=args.data_dir,
                                     workers_per_run=args.workers_per_run,
                                     max_parallel_runs=args.max_parallel_runs, dask_address=args.dask_address)
    except ValidationError as exc:
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"])
            print(f"biaxdem serve: {loc + ': ' if loc else ''}{err['msg']}", file=sys.stderr)
        return 2

    from .app import create_app
    from .dispatcher import DataDirLocked, Dispatcher
    from .serving import serve

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        # fail here with a clear message rather than inside uvicorn's lifespan
        Dispatcher.lock_data_dir(settings.data_dir).close()
    except DataDirLocked as exc:
        print(f"biaxdem serve: {exc}", file=sys.stderr)
        return 1
    app = create_app(settings)
    print(f"biaxdem service: http://{settings.host}:{settings.port}/ (data in {settings.data_dir})", file=sys.stderr)
    return 0 if serve(app, settings, log_level=args.log_level) else 1


if __name__ == "__main__":
    sys.exit(main())
