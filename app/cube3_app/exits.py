"""One exit code per kind of failure, the same in every `cube3` subcommand, and the one-line
error each failure prints (never a traceback). `cube3 --help` shows TABLE."""
from __future__ import annotations

import sys

OK = 0
INCOMPLETE = 1     # it ran, but did less than asked (scan: not every step recorded)
USAGE = 2          # a bad command line or argument value
INPUT = 3          # the input file cannot be read (missing, truncated, not a volume)
OUTPUT = 4         # the output cannot be written
REFUSED = 5        # the server refused the request (its status is printed)
UNREACHABLE = 6    # cannot connect to the server
TIMEOUT = 7        # connected, but no answer (a frame, a dataset) within --timeout or --wait
INTERRUPTED = 130  # Ctrl-C

TABLE = """exit codes (every subcommand):
  0    done
  1    incomplete: it ran but did less than asked (scan: not every step recorded)
  2    bad command line or argument value (checked before connecting)
  3    the input file cannot be read (missing, truncated, not a volume)
  4    the output cannot be written
  5    the server refused the request (its status is printed)
  6    cannot connect to the server (is `cube3 serve` running?)
  7    connected, but no frame or dataset within --timeout / --wait
  130  interrupted
"""


class CannotConnect(TimeoutError):
    """No server answered at the address within --connect-timeout (a TimeoutError, so that a
    producer reconnecting after a server restart keeps trying)."""


class CannotWrite(Exception):
    """An output file or folder cannot be written; the message names it."""


class NoAnswer(Exception):
    """The server is there, but what was waited for did not come in time."""


def report(command: str, exc: BaseException, server: str | None) -> int:
    """Print the error of `cube3 COMMAND` and return its exit code; re-raise what is not a
    failure this table knows (a bug: its traceback is wanted)."""
    import grpc

    from cube3.io import VolumeFileError
    from cube3_client.producer import ProducerGaveUp

    def fail(code: int, text: str) -> int:
        print(f"cube3 {command}: error: {text}", file=sys.stderr)
        return code

    if isinstance(exc, KeyboardInterrupt):
        return INTERRUPTED
    if isinstance(exc, (CannotConnect, ProducerGaveUp)):
        return fail(UNREACHABLE, str(exc))
    if isinstance(exc, (NoAnswer, TimeoutError)):
        return fail(TIMEOUT, str(exc) or f"{server} did not answer in time")
    if isinstance(exc, CannotWrite):
        return fail(OUTPUT, str(exc))
    if isinstance(exc, grpc.RpcError):
        code = exc.code().name if hasattr(exc, "code") and exc.code() else "ERROR"
        details = exc.details() if hasattr(exc, "details") else str(exc)
        if code == "UNAVAILABLE":
            return fail(UNREACHABLE, f"lost the connection to {server}: {details}")
        return fail(REFUSED, f"from {server}: {code}: {details}")
    if isinstance(exc, (VolumeFileError, FileNotFoundError)):
        return fail(INPUT, str(exc))
    if isinstance(exc, (ValueError, TypeError)):
        return fail(USAGE, str(exc))
    raise exc
