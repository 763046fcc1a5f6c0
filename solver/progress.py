"""A progress bar on stderr for the CLI and ``reproduce``: a callable that
takes the fraction done (0..1), so it plugs into every ``progress=`` hook."""
from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["ProgressBar"]


class ProgressBar:
    """tqdm bar on stderr, shown only for runs longer than ~2 s, redrawn at
    most once a second (short logs when stderr is a file)."""

    def __init__(self, desc: str):
        self.bar = tqdm(total=1000, desc=desc, file=sys.stderr, delay=2.0, mininterval=1.0,
                        bar_format="{l_bar}{bar}| {elapsed}<{remaining}")

    def __call__(self, fraction: float) -> None:
        self.bar.update(int(round(1000 * min(max(fraction, 0.0), 1.0))) - self.bar.n)

    def close(self) -> None:
        self.bar.close()
