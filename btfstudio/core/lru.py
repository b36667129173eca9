"""A thread-safe least-recently-used cache of numpy arrays, bounded in bytes.

Used where the same large arrays are asked for again and again in an interactive session: the seeded
white noise of MRF synthesis (:mod:`btfstudio.core.models.mrf.noise`) and the synthesised subspace images of a
probabilistic BTF model (:meth:`btfstudio.core.models.mrf.model.ProbabilisticBTFModel.subspace_image`). An
analyst who pages through many sizes and seeds would otherwise keep every image ever made.

The newest entry is always kept, even when it alone is over the bound, so a caller always gets its
array back from the cache. Arrays are stored read-only and returned as they are stored.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Hashable

import numpy as np


class ArrayLRU:
    """``get(key, make)`` returns the cached array for ``key`` or stores ``make()``; at most ``max_bytes``
    are kept (least recently used first out)."""

    def __init__(self, max_bytes: int):
        if max_bytes < 0:
            raise ValueError(f"ArrayLRU: max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._d: "OrderedDict[Hashable, np.ndarray]" = OrderedDict()
        self._lock = threading.Lock()
        self.nbytes = 0

    def __len__(self) -> int:
        return len(self._d)

    def __contains__(self, key) -> bool:
        return key in self._d

    def get(self, key: Hashable, make: Callable[[], np.ndarray]) -> np.ndarray:
        with self._lock:
            a = self._d.get(key)
            if a is not None:
                self._d.move_to_end(key)
                return a
        a = np.asarray(make())          # made outside the lock: it may be slow
        a.setflags(write=False)
        with self._lock:
            old = self._d.get(key)
            if old is not None:         # another thread made it meanwhile: keep one copy
                self._d.move_to_end(key)
                return old
            self._d[key] = a
            self.nbytes += a.nbytes
            while self.nbytes > self.max_bytes and len(self._d) > 1:
                _, gone = self._d.popitem(last=False)
                self.nbytes -= gone.nbytes
        return a

    def clear(self) -> None:
        with self._lock:
            self._d.clear()
            self.nbytes = 0
