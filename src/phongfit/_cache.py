"""A bounded least-recently-used cache, safe across threads: what phongfit keeps between calls
(compiled programs, traced visibility) is kept in these, keyed by structure, and nothing else
is."""

import collections
import threading
from collections.abc import Callable, Hashable


class LRUCache:
    """A least-recently-used map of structure keys to values, safe across threads."""

    def __init__(self, size: int):
        self.size = size
        self._values: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, build: Callable[[], object]):
        """The value for `key`, made by `build()` (outside the lock) if it is not kept."""
        with self._lock:
            if key in self._values:
                self._values.move_to_end(key)
                return self._values[key]
        value = build()
        with self._lock:
            self._values[key] = value
            while len(self._values) > self.size:
                self._values.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._values.clear()

    def __len__(self) -> int:
        return len(self._values)
