"""Bounded caches: what is built once per arm (or per settings) and reused, least recently
used first out.

A program that makes many :class:`models.Arm` objects (a sweep over perturbed models, one
arm per calibration) would otherwise keep every one alive with everything built for it.
Each cache holds at most ``maxsize`` entries; its values may hold the key's arm (they do:
a kernel, a system), so a weak key would never be released -- a size bound is.

Thread safety: a lookup and an insertion each hold the cache's lock; two threads that miss
at once may both build the value (the same value: building is deterministic), and the later
one is kept.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any, Callable, Hashable

#: the default bound of the per-arm caches: the catalog's arms and a few of the caller's own
ARMS_MAX = 32


class LRU:
    """A dict of at most ``maxsize`` entries; a hit makes its entry the most recent, an
    insertion beyond the bound drops the least recent."""

    def __init__(self, maxsize: int):
        if maxsize < 1:
            raise ValueError(f"LRU maxsize must be >= 1, got {maxsize}")
        self.maxsize = maxsize
        self._d: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._d)

    def get(self, key: Hashable, default: Any = None) -> Any:
        with self._lock:
            v = self._d.get(key, default)
            if v is not default:
                self._d.move_to_end(key)
            return v

    def put(self, key: Hashable, value: Any) -> None:
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.maxsize:
                self._d.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._d.clear()


class ArmCache(LRU):
    """Values built once per arm object, keyed by ``id(arm)`` and kept with the arm (so an id
    is never reused while its entry lives, and a hit is checked to be the same object)."""

    def __init__(self, maxsize: int = ARMS_MAX):
        super().__init__(maxsize)

    def of(self, arm: Any, build: Callable[[Any], Any]) -> Any:
        """The value for ``arm``, built by ``build(arm)`` on a miss."""
        hit = self.get(id(arm))
        if hit is None or hit[0] is not arm:
            hit = (arm, build(arm))
            self.put(id(arm), hit)
        return hit[1]
