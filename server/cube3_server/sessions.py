"""Sessions: who is connected, what they hold, and the limits on both."""
from __future__ import annotations

import collections
import secrets
import threading
import time
from dataclasses import dataclass, field

from .auth import ANONYMOUS, Principal
from .config import Limits
from .errors import NotFound, ResourceExhausted


@dataclass
class Session:
    id: str
    client_name: str
    opened: float = field(default_factory=time.monotonic)
    last_used: float = field(default_factory=time.monotonic)
    bytes_held: int = 0
    datasets: set = field(default_factory=set)  # names of the datasets it uploaded
    active_streams: int = 0                     # a session with a live stream is never idle
    principal: Principal = ANONYMOUS            # who opened it (cube3_server.auth)


class SessionManager:
    """Open/close/lookup with the server's limits; thread-safe."""

    def __init__(self, limits: Limits, clock=time.monotonic):
        self.limits = limits
        self._clock = clock
        self._lock = threading.Lock()
        self._sessions: dict[str, Session] = {}
        # Recently expired ids, so a late call hears "expired" rather than "unknown".
        self._expired: collections.OrderedDict[str, float] = collections.OrderedDict()
        self._just_expired: list[Session] = []

    def open(self, client_name: str = "", principal: Principal = ANONYMOUS) -> Session:
        with self._lock:
            self._expire_locked()
            if len(self._sessions) >= self.limits.max_sessions:
                raise ResourceExhausted(f"max_sessions = {self.limits.max_sessions} sessions are open; "
                                        "close one or wait for an idle one to expire")
            s = Session(secrets.token_hex(16), client_name[:200], principal=principal)
            self._sessions[s.id] = s
            return s

    def get(self, session_id: str) -> Session:
        """The session, touched; NOT_FOUND if unknown, RESOURCE_EXHAUSTED if it idled out."""
        with self._lock:
            self._expire_locked()
            s = self._sessions.get(session_id)
            if s is None:
                if session_id in self._expired:
                    raise ResourceExhausted(f"session {session_id!r} was closed after idle_timeout "
                                            f"{self.limits.idle_timeout_s:g} s; open a new session")
                raise NotFound(f"session_id {session_id!r} is not an open session")
            s.last_used = self._clock()
            return s

    def find(self, session_id: str) -> Session | None:
        with self._lock:
            return self._sessions.get(session_id)

    def close(self, session_id: str) -> Session:
        with self._lock:
            s = self._sessions.pop(session_id, None)
            if s is None:
                raise NotFound(f"session_id {session_id!r} is not an open session")
            return s

    def reserve(self, session: Session, nbytes: int, what: str) -> None:
        """Count nbytes against the session's limit or raise RESOURCE_EXHAUSTED."""
        with self._lock:
            if session.bytes_held + nbytes > self.limits.max_session_bytes:
                raise ResourceExhausted(
                    f"{what} needs {nbytes} bytes; session {session.id[:8]} holds {session.bytes_held} of "
                    f"max_session_bytes = {self.limits.max_session_bytes}")
            session.bytes_held += nbytes

    def release(self, session: Session, nbytes: int) -> None:
        with self._lock:
            session.bytes_held = max(0, session.bytes_held - nbytes)

    def stream_started(self, session: Session) -> None:
        with self._lock:
            session.active_streams += 1

    def stream_ended(self, session: Session) -> None:
        with self._lock:
            session.active_streams -= 1
            session.last_used = self._clock()

    def _expire_locked(self) -> list[Session]:
        now = self._clock()
        gone = [s for s in self._sessions.values()
                if s.active_streams == 0 and now - s.last_used > self.limits.idle_timeout_s]
        for s in gone:
            del self._sessions[s.id]
            self._expired[s.id] = now
        while len(self._expired) > 4096:
            self._expired.popitem(last=False)
        self._just_expired.extend(gone)
        return gone

    def expire_idle(self) -> list[Session]:
        """Sessions expired since the last call (so their datasets can be freed)."""
        with self._lock:
            self._expire_locked()
            gone, self._just_expired = self._just_expired, []
            return gone

    def __len__(self) -> int:
        return len(self._sessions)
