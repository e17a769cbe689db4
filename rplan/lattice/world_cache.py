"""A cache of per-world values bounded by the worlds' states, not only by their number.

A state graph and its edges cost about 250 bytes a state, and the worlds rule (c) searches in
(:mod:`rplan.lattice.local_search`) range from a few thousand states to over a million: a cache of
the last few worlds thrashes when the searches visit dozens of sizes in turn, and one of all of
them may hold gigabytes. :class:`WorldCache` keeps the latest :data:`KEEP_LATEST` values always (what a
``functools.lru_cache(maxsize=8)`` kept) and older ones while the states of all held stay within
its budget.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

#: Values kept whatever their size (the least recently used beyond them go first once over budget).
KEEP_LATEST = 8
#: Most values held at once.
MAX_HELD = 256


class WorldCache:
    """Least recently used first, evicted while over :data:`MAX_HELD` or, beyond the latest
    :data:`KEEP_LATEST`, over ``states`` world states in all."""

    def __init__(self, states: int) -> None:
        self.states = int(states)
        self._held: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._total = 0
        self._lock = threading.Lock()  # the dataset's search threads share the cache

    def get(self, key: Hashable, n_states: int, make: Callable[[], Any]) -> Any:
        """The value of ``key`` (a world of ``n_states`` states), made by ``make()`` when not held."""
        with self._lock:
            if key in self._held:
                self._held.move_to_end(key)
                return self._held[key][0]
        value = make()  # outside the lock: another world's value may be made meanwhile
        with self._lock:
            if key not in self._held:
                self._held[key] = (value, int(n_states))
                self._total += int(n_states)
            while len(self._held) > MAX_HELD or len(self._held) > KEEP_LATEST and self._total > self.states:
                _, (_, n) = self._held.popitem(last=False)
                self._total -= n
        return value

    def __len__(self) -> int:
        return len(self._held)

    def clear(self) -> None:
        with self._lock:
            self._held.clear()
            self._total = 0
