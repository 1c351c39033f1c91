"""Group commit: concurrent callers share one transaction, and so one fsync.

A durable SQLite commit costs one fdatasync of the WAL (about 4 ms on the project machine's disk),
and SQLite has a single writer, so committing every append on its own caps a database file at a few
hundred appends per second however many threads call. Here callers queue up; the one at the front
(the leader) takes everyone queued (up to max_batch), runs `commit` on the whole batch in one
transaction, hands each caller its own outcome and wakes them; the next caller at the front leads the
next batch. No background thread: a lone caller leads its own batch of one at no extra cost, and a
caller is released only after the transaction holding its item has committed.

`commit(items)` returns one outcome per item (None = committed, or the exception to raise in that
caller) and must leave no item half-done: an item's failure must not affect the others, and a
failure of the transaction itself must be reported for every item.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from .errors import StoreError

T = TypeVar("T")

Outcome = BaseException | None


@dataclass
class _Pending(Generic[T]):
    item: T
    done: bool = False
    outcome: Outcome = None


class GroupCommit(Generic[T]):
    def __init__(self, commit: Callable[[Sequence[T]], Sequence[Outcome]], max_batch: int = 64):
        self._commit = commit
        self._max_batch = max_batch
        self._queue: deque[_Pending[T]] = deque()
        self._cond = threading.Condition()

    def submit(self, item: T) -> None:
        """Commit `item` together with whatever else is queued; raise its own exception if it failed."""
        me = _Pending(item)
        with self._cond:
            self._queue.append(me)
            while not me.done and self._queue[0] is not me:
                self._cond.wait()
            if me.done:  # a leader committed (or refused) it for us
                _raise(me.outcome)
                return
            batch = [self._queue[i] for i in range(min(len(self._queue), self._max_batch))]
        try:
            outcomes = list(self._commit([p.item for p in batch]))
            if len(outcomes) != len(batch):
                raise RuntimeError(f"group commit returned {len(outcomes)} outcomes for {len(batch)} items")
        except BaseException as exc:
            # each caller gets its own exception object: one instance raised in many threads would
            # have its traceback rewritten by all of them
            outcomes = [exc, *(_batch_failed(exc) for _ in batch[1:])]
        with self._cond:
            for pending, outcome in zip(batch, outcomes, strict=True):
                pending.outcome = outcome
                pending.done = True
                self._queue.popleft()
            self._cond.notify_all()
        _raise(me.outcome)

    @property
    def queued(self) -> int:
        """Callers waiting or committing now (for tests and metrics)."""
        with self._cond:
            return len(self._queue)


def _batch_failed(exc: BaseException) -> StoreError:
    error = StoreError(f"the transaction holding this append failed: {exc}")
    error.__cause__ = exc
    return error


def _raise(outcome: Outcome) -> None:
    if outcome is not None:
        raise outcome
