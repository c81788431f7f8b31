"""Inter-process file locks for cache entries that several processes may want at once (sweep workers).

An entry (a demo dataset, a feature-cache file) is made once: a process that finds it missing takes the entry's
lock, looks again (another process may have made it while this one waited), and only then makes it; the others
wait on the lock and then read what the first one wrote. The lock is a hidden file beside the entry
(``.<name>.lock``, left in place: waiters share its inode), taken with ``filelock`` (``flock`` on POSIX: the
OS releases it when a process dies, so a killed worker leaves no stale lock). Workers on several machines need
a shared file system whose locks all of them see.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock, Timeout

__all__ = ["lock_path", "entry_lock"]

log = logging.getLogger(__name__)


def lock_path(entry: str | Path) -> Path:
    """The lock file of ``entry``: ``.<name>.lock`` in the entry's folder."""
    entry = Path(entry)
    return entry.with_name(f".{entry.name}.lock")


@contextmanager
def entry_lock(entry: str | Path, what: str = "") -> Iterator[None]:
    """Hold ``entry``'s lock for the block (waiting as long as another process holds it).

    ``what`` names the entry in the log line written when this process has to wait (e.g. "demos open_microwave").
    """
    path = lock_path(entry)
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(path)
    try:
        lock.acquire(timeout=0)
    except Timeout:  # someone else is making it: say why we stall, then wait for them
        log.info("waiting for another process to finish %s (%s)", what or Path(entry).name, path)
        lock.acquire()
    try:
        yield
    finally:
        lock.release()
