"""One observer type for the backend: a list of callbacks called with the same arguments.

As cflib's ``Caller``: ``add(fn)`` (returns a function that removes it again), ``remove(fn)``
and ``call(*args)``. The session's event bus, the arbiter's events and anything else that
tells listeners about something use it, so every observer is added, removed and isolated the
same way.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Generic, ParamSpec

P = ParamSpec("P")


class Caller(Generic[P]):
    """Thread-safe callbacks ``fn(*args, **kwargs)``, called in the order they were added.

    ``call`` runs on the caller's thread with no lock held (a callback may add or remove
    callbacks, or call back into its source). A callback that raises is counted in
    ``failures`` and otherwise ignored: one faulty listener must not stop the others or the
    link thread that calls them.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._callbacks: list[Callable[P, object]] = []
        self.failures = 0

    def add(self, fn: Callable[P, object]) -> Callable[[], None]:
        """Call ``fn`` from now on; returns a function that removes it again."""
        with self._lock:
            self._callbacks.append(fn)
        return lambda: self.remove(fn)

    def remove(self, fn: Callable[P, object]) -> None:
        """Stop calling ``fn`` (no error if it was not added)."""
        with self._lock:
            if fn in self._callbacks:
                self._callbacks.remove(fn)

    def call(self, *args: P.args, **kwargs: P.kwargs) -> None:
        """Call every callback with these arguments."""
        with self._lock:
            callbacks = list(self._callbacks)
        for fn in callbacks:
            try:
                fn(*args, **kwargs)
            except Exception:
                self.failures += 1

    def __len__(self) -> int:
        with self._lock:
            return len(self._callbacks)
