"""The `cube3` subcommands: serve (the server), render (a file on the embedded device, or one
frame of a server's dataset with --server), scan (a producer feeding a 4D series), view
(frames streamed from a server), upload and datasets (a server's datasets)."""
from __future__ import annotations

import argparse

from . import datasets, remote, render, serve


def register(sub: argparse._SubParsersAction) -> None:
    serve.register(sub)
    render.register(sub)
    remote.register(sub)
    datasets.register(sub)
