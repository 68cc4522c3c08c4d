"""Acquisition: time steps streamed in, recorded, committed and acknowledged."""
from __future__ import annotations


def reopen_recordings(record_dir, loader) -> list:
    return []
