"""A byte-bounded LRU cache of decoded traces.

Decoding a stored trace (a compressed ``.npz`` blob) costs far more than everything else in a
trace request: about 13 ms for 20,000 steps and 65 ms for 100,000 on the project's machine. A
trace never changes once written, and a dashboard asks for the same one again and again (zoom,
field choice, live view), so the server keeps recently used ones decoded.

Keys are ``(run id, run created_at, attempt, episode)``: rows are never updated, and a run id
that SQLite hands out again after a delete comes with a new ``created_at``, so a stale entry can
never be served.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np

Arrays = dict[str, np.ndarray]


class TraceCache:
    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._entries: OrderedDict[Hashable, tuple[Arrays, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()  # handlers run in a thread pool
        self.hits = 0
        self.misses = 0

    def get_or_load(self, key: Hashable, load: Callable[[], Arrays]) -> Arrays:
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                self._entries.move_to_end(key)
                self.hits += 1
                return entry[0]
            self.misses += 1
        arrays = load()  # outside the lock: decoding is slow and other keys may be served
        for values in arrays.values():
            values.setflags(write=False)  # shared between requests: nobody may change them
        size = sum(values.nbytes for values in arrays.values())
        if size > self.max_bytes:
            return arrays
        with self._lock:
            if key not in self._entries:
                self._entries[key] = (arrays, size)
                self._bytes += size
            while self._bytes > self.max_bytes:
                _, (_, evicted) = self._entries.popitem(last=False)
                self._bytes -= evicted
        return arrays

    @property
    def size_bytes(self) -> int:
        return self._bytes
