"""The pose thread: executes the engine's generator and sink calls in order, off the
audio path (``EngineConfig.pose_thread``)."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from learn2dance.realtime.engine.ops import PoseOp
from learn2dance.realtime.errors import L2DError


@dataclass
class _Call:
    """Run ``fn(*args)`` on the pose thread; its exception goes to ``errors``."""

    fn: Callable[..., Any]
    args: tuple
    errors: list[BaseException] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)


class PoseThread:
    """Executes the engine's pose operations in order, off the audio path.

    The engine thread puts the operations of each block, as one list, into a bounded
    queue (``maxsize`` lists; full = the engine waits: back-pressure, never a drop, so the
    frames are exactly those of an inline run). An exception is kept in :attr:`error`
    (re-raised by the engine at the next block) and the thread keeps draining so the
    engine never blocks on a dead consumer."""

    def __init__(self, execute: Callable[[PoseOp], None], maxsize: int) -> None:
        self._execute = execute
        self.q: queue.Queue = queue.Queue(maxsize=max(16, int(maxsize)))
        self.error: BaseException | None = None
        self.cpu_s = 0.0
        self.c0 = 0.0  #: the thread's CPU clock when it started (s)
        self.thread = threading.Thread(target=self._run, name="l2d-poses", daemon=True)
        self.thread.start()

    def put(self, ops: Sequence[PoseOp]) -> None:
        """Queue the operations of one block."""
        self.q.put(ops)

    def call(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the pose thread after everything queued; wait for it and
        re-raise its exception here."""
        c = _Call(fn, args)
        self.q.put(c)
        while not c.done.wait(0.5):
            if not self.thread.is_alive():
                raise L2DError("pose thread died")
        if c.errors:
            raise c.errors[0]

    def _run(self) -> None:
        c0 = self.c0 = time.thread_time()
        while True:
            item = self.q.get()
            if item is None:
                break
            if isinstance(item, _Call):
                try:
                    item.fn(*item.args)
                except BaseException as e:  # noqa: BLE001 - re-raised by call()
                    item.errors.append(e)
                finally:
                    item.done.set()
                continue
            if self.error is not None:
                continue
            try:
                for op in item:  # the operations of one block, in order
                    self._execute(op)
            except BaseException as e:  # noqa: BLE001 - reported on the engine thread
                self.error = e
        self.cpu_s = time.thread_time() - c0

    def close(self) -> None:
        self.q.put(None)
        self.thread.join()
