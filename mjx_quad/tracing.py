"""Settings read while a program is traced: how the patched MJX functions (`solver_loop`,
`static_sums`) learn what the `step` being traced asked for. Per thread, because the package
also traces programs in a background thread."""

from __future__ import annotations

import contextlib
import threading


class Settings(threading.local):
    """Named settings with defaults, one copy a thread; `set` changes some for a `with` block."""

    def __init__(self, **defaults):
        self.__dict__.update(defaults)

    @contextlib.contextmanager
    def set(self, **values):
        before = {k: getattr(self, k) for k in values}
        self.__dict__.update(values)
        try:
            yield
        finally:
            self.__dict__.update(before)
