"""Subcommands that run on the embedded device (no server): render."""
from __future__ import annotations

import argparse

from . import render


def register(sub: "argparse._SubParsersAction") -> None:
    render.register(sub)
