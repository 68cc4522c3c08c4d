"""A producer that survives a server restart: the steps it sent stay with it until they are
acknowledged; when the call fails because the server went away, it reconnects with backoff,
asks where the series stands (AcquireReady.next_step), sends again the steps not recorded,
and gives up only after `retry_for` seconds without a server. Every step is recorded once:
a step the server recorded before it died (its ack lost with the connection) is below
next_step and is not sent again.

    with Producer(lambda: Client(address), "live", shape, np.uint16, scalar_range=(0, 4095)) as p:
        for i in range(n):
            p.send(p.first + i, volume(i))       # acks: p.acked (StepAck), also p.on_ack(ack)
"""
from __future__ import annotations

import collections
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import grpc
import numpy as np

if TYPE_CHECKING:
    from cube3_wire.v1 import acquisition_pb2 as apb

    from .sync import Client, SyncAcquisition

# The call failed because the server is not there (killed, restarting, the network): retry.
GONE = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED, grpc.StatusCode.UNKNOWN,
        grpc.StatusCode.DEADLINE_EXCEEDED)


def gone(exc: grpc.RpcError) -> bool:
    """The server went away: one of GONE, or INTERNAL from gRPC's own transport ("Internal error
    from Core": a stream broken off while this side was writing, as when the server is killed),
    not an INTERNAL the server answered."""
    code = exc.code()
    return code in GONE or (code == grpc.StatusCode.INTERNAL and "from Core" in str(exc.details() or ""))


class ProducerGaveUp(RuntimeError):
    """No server accepted the series again within retry_for seconds."""


class Producer:
    def __init__(self, connect: Callable, dataset: str, shape, dtype, *, retry_for: float = 60.0,
                 slabs: int = 1, append: bool = False, on_ack: Callable | None = None,
                 on_retry: Callable[[str], None] | None = None, connect_timeout: float = 30.0, **acquire_kwargs):
        self._connect = connect  # () -> a cube3_client.Client (new channel each time)
        self.dataset, self.shape, self.dtype = dataset, tuple(shape), np.dtype(dtype)
        self.retry_for, self.slabs = float(retry_for), int(slabs)
        self._append = append
        self.connect_timeout = float(connect_timeout)
        self._kwargs = acquire_kwargs
        self.on_ack = on_ack or (lambda ack: None)
        self.on_retry = on_retry or (lambda text: None)
        self.pending: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()  # sent, not acked
        self.acked: list = []
        self.reconnects = 0
        self.recorded_unacked: list[int] = []  # steps the server recorded but whose ack was lost with it
        self._client: Client | None = None
        self._acq: SyncAcquisition | None = None
        self.first = 0
        self.ready: apb.AcquireReady | None = None  # AcquireReady of the first connection (series, recording)

    # ------------------------------------------------------------ connection
    @property
    def _call(self) -> SyncAcquisition:
        assert self._acq is not None, "the producer is connected (inside `with`)"
        return self._acq

    def __enter__(self) -> Producer:
        self._open(self._append, self.connect_timeout)
        self.ready = ready = self._call.ready
        assert ready is not None, "start() has read AcquireReady"
        self.first = ready.next_step
        return self

    def __exit__(self, *exc) -> None:
        self._drop()

    def _open(self, append: bool, wait: float) -> None:
        client = self._client = self._connect()
        client.wait_ready(wait)
        self._acq = client.acquire(self.dataset, self.shape, self.dtype, append=append, **self._kwargs)
        self._acq.start()

    def _drop(self) -> None:
        if self._acq is not None:
            self._acq.abort()
            self._acq = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def _reconnect(self, why: grpc.RpcError) -> None:
        """Back to a server that takes the series again, and every step it has not recorded
        sent again; tries until retry_for has passed (raises ProducerGaveUp)."""
        deadline = time.monotonic() + self.retry_for
        delay = 0.2
        self.on_retry(f"{why.code().name}: {why.details()}; reconnecting for up to {self.retry_for:g} s")
        while True:
            self._drop()
            try:
                self._open(True, max(0.5, min(5.0, deadline - time.monotonic())))  # the series exists: append
                next_step = self._call.ready.next_step
                for step in [s for s in self.pending if s < next_step]:  # recorded before the server went away
                    del self.pending[step]
                    self.recorded_unacked.append(step)
                for step, volume in self.pending.items():
                    self._call.send_step(step, volume, slabs=self.slabs)
                break
            except (grpc.RpcError, TimeoutError) as exc:
                code = exc.code() if isinstance(exc, grpc.RpcError) else grpc.StatusCode.DEADLINE_EXCEEDED
                # FAILED_PRECONDITION: the server still counts the old stream as the series' producer.
                if isinstance(exc, grpc.RpcError) and not gone(exc) and code != grpc.StatusCode.FAILED_PRECONDITION:
                    raise
                if time.monotonic() + delay > deadline:
                    text = f"{code.name}: {exc.details()}" if isinstance(exc, grpc.RpcError) else "no answer"
                    raise ProducerGaveUp(f"no server took the series {self.dataset!r} again within "
                                         f"{self.retry_for:g} s (last: {text})") from None
                time.sleep(delay)
                delay = min(2.0, delay * 2)
        self.reconnects += 1
        self.on_retry(f"reconnected: the server has the series up to step {next_step - 1}; "
                      f"sent {len(self.pending)} unacknowledged step(s) again")

    # ------------------------------------------------------------ steps
    def _take_acks(self, wait: bool = False) -> None:
        while True:
            if not wait and not self._call.ack_ready():
                return
            ack = self._call.next_ack(None if wait else 5)
            if ack is None:
                err = self._call.error
                if err is not None:
                    raise err
                return
            self.pending.pop(ack.step, None)
            self.acked.append(ack)
            self.on_ack(ack)

    def _retrying(self, action) -> None:
        """action(), reconnecting (which sends every pending step again) and repeating it while
        the server is gone."""
        while True:
            try:
                action()
                return
            except grpc.RpcError as exc:
                if not gone(exc):
                    raise
                self._reconnect(exc)

    def send(self, step: int, volume: np.ndarray) -> None:
        """Send one step; it is kept until acknowledged (and sent again after a reconnect)."""
        self.pending[step] = volume
        try:
            self._call.send_step(step, volume, slabs=self.slabs)
        except grpc.RpcError as exc:
            if not gone(exc):
                raise
            self._reconnect(exc)  # sends this step too
        self._retrying(self._take_acks)

    @property
    def recorded(self) -> int:
        """Steps the server has: acknowledged, or recorded before it went away (the ack lost)."""
        return len(self.acked) + len(self.recorded_unacked)

    def finish(self) -> list:
        """Wait for every step's acknowledgement (reconnecting as needed); returns all acks."""
        def drain():
            acks = self._call.finish()
            for ack in acks:
                self.pending.pop(ack.step, None)
                self.acked.append(ack)
                self.on_ack(ack)
            if self.pending:  # the stream ended without acking them: the server went away
                raise _Gone()
        self._retrying(drain)
        return self.acked


class _Gone(grpc.RpcError):
    def code(self):
        return grpc.StatusCode.UNAVAILABLE

    def details(self):
        return "the stream ended before every step was acknowledged"
