"""Progress bars of the long commands: tqdm on stderr, shown only when asked for and stderr is a terminal (a
log file or a pipe gets no bar lines between its error and result lines)."""

from __future__ import annotations

import sys


def progress_bar(iterable=None, enabled: bool = True, **kwargs):
    """``tqdm(iterable, **kwargs)``, disabled unless ``enabled`` and stderr is a terminal."""
    from tqdm.auto import tqdm

    tty = getattr(sys.stderr, "isatty", lambda: False)()
    return tqdm(iterable, disable=not (enabled and tty), file=sys.stderr, **kwargs)
