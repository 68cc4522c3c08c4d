"""The progress bar of the long commands (render's frames, scan's steps): rich, on stderr, only
when stderr is a terminal."""
from __future__ import annotations

import sys


def progress(quiet: bool, total: int, what: str):
    """A rich progress bar on stderr when it is a terminal (and more than one frame)."""
    import contextlib

    if quiet or total < 2 or not sys.stderr.isatty():
        class Null:
            def advance(self, *_):
                pass
        return contextlib.nullcontext(Null())
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    class Bar:
        def __enter__(self):
            self.p = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                              console=Console(stderr=True), transient=True)
            self.p.__enter__()
            self.task = self.p.add_task(what, total=total)
            return self

        def advance(self, n=1):
            self.p.advance(self.task, n)

        def __exit__(self, *exc):
            return self.p.__exit__(*exc)
    return Bar()
