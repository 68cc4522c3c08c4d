"""The error a wire message's bad field raises (the server answers it with INVALID_ARGUMENT)."""
from __future__ import annotations


class InvalidField(ValueError):
    """A wire field with a bad value; the message names the field as the client wrote it."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message
