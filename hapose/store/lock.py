"""One writer per store: a lock file inside the store, held while it is written.

``STORE/.hapose-lock`` holds the writer's host, pid, start time and a random token as JSON. It is
created atomically: ``O_CREAT | O_EXCL`` for a local folder, fsspec's exclusive-create mode
(``"xb"``) for a URL where the filesystem supports it (local, memory, object stores with
conditional writes), and otherwise an existence check followed by a write, which narrows the race
without closing it. It is released at the end of the run (also on errors and Ctrl-C). A lock left
by a process that is no longer running on this host (killed, machine crashed before a reboot) is
taken over with a warning; one of a live process, or of another host, is refused naming the
holder. Readers never take the lock.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import sys
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from hapose.errors import StoreError, StoreLockedError
from hapose.store.advice import locked_by_holder, locked_without_record
from hapose.store.location import local_path, os_error_line, url_filesystem

logger = logging.getLogger(__name__)

LOCK_NAME = ".hapose-lock"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    except (OverflowError, ValueError):
        return False
    return True


def _process_start(pid: int) -> float | None:
    """When process ``pid`` started (Unix time), from /proc on Linux; None elsewhere."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        btime = next(int(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                     if line.startswith("btime "))
        return btime + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def holder_is_running(record: dict) -> bool | None:
    """Whether the process a lock record names still runs: True or False on this host, None
    (cannot tell) for another host."""
    if record.get("host") != socket.gethostname():
        return None
    pid = record.get("pid")
    if not isinstance(pid, int) or not _pid_alive(pid):
        return False
    started = _process_start(pid)
    since = record.get("since_unix")
    # A pid reused by a process that started after the lock was taken is not the holder.
    return not (started is not None and isinstance(since, (int, float)) and started > since + 2.0)


class StoreLock:
    """The write lock of the store at ``location`` (a folder or an fsspec URL).

    Use as a context manager, or :meth:`acquire` then :meth:`release`.

    Raises:
        StoreLockedError: (from :meth:`acquire`) another live process holds the lock.
    """

    def __init__(self, location: str | Path, *, storage_options: dict[str, Any] | None = None):
        self.location = str(location)
        self.storage_options = storage_options
        self._path = local_path(self.location)
        if self._path is not None:
            self.display = str(self._path / LOCK_NAME)
        else:
            self._fs, root = url_filesystem(self.location, storage_options)
            self._key = root.rstrip("/") + "/" + LOCK_NAME
            self.display = self.location.rstrip("/") + "/" + LOCK_NAME
        self.record: dict | None = None

    @property
    def held(self) -> bool:
        return self.record is not None

    def _new_record(self) -> dict:
        now = time.time()
        return {
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "since": datetime.fromtimestamp(now, timezone.utc).isoformat(timespec="seconds"),
            "since_unix": now,
            "command": " ".join(sys.argv),
            "token": uuid.uuid4().hex,
        }

    # --- the file, local or fsspec ---------------------------------------------------------------

    def _create(self, data: bytes) -> bool:
        """Create the lock file holding ``data`` unless it exists; whether it was created."""
        if self._path is not None:
            try:
                fd = os.open(self._path / LOCK_NAME, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                return False
            except OSError as exc:  # a read-only store, permissions: before anything else is written
                raise StoreError(f"{os_error_line(self._path, exc, 'written')}; choose a writable location") from None
            try:
                os.write(fd, data)
                os.fsync(fd)
            finally:
                os.close(fd)
            return True
        try:
            with self._fs.open(self._key, "xb") as f:
                f.write(data)
            return True
        except FileExistsError:
            return False
        except (NotImplementedError, ValueError, TypeError):
            # No exclusive create on this filesystem: check, then write (a narrow race remains).
            if self._fs.exists(self._key):
                return False
            self._fs.pipe_file(self._key, data)
            return True

    def _read(self) -> dict | None:
        """The lock file's record; None when there is none; ``{}`` when it is not a valid record."""
        try:
            if self._path is not None:
                raw = (self._path / LOCK_NAME).read_bytes()
            else:
                raw = self._fs.cat_file(self._key)
        except FileNotFoundError:
            return None
        try:
            record = json.loads(raw)
        except ValueError:
            return {}
        return record if isinstance(record, dict) else {}

    def _remove_if(self, token: str | None) -> bool:
        """Delete the lock file if it still holds ``token``; whether it was deleted."""
        if self._path is not None:
            lock = self._path / LOCK_NAME
            # Move it aside first: if another process took over in between, put its lock back.
            aside = lock.with_name(f"{LOCK_NAME}.{uuid.uuid4().hex}.old")
            try:
                os.rename(lock, aside)
            except FileNotFoundError:
                return False
            try:
                moved = json.loads(aside.read_bytes())
            except ValueError:
                moved = {}
            if isinstance(moved, dict) and moved.get("token") == token:
                aside.unlink()
                return True
            with contextlib.suppress(FileExistsError):
                os.link(aside, lock)
            aside.unlink()
            return False
        record = self._read()
        if record is None or record.get("token") != token:
            return False
        self._fs.rm_file(self._key)
        return True

    # --- the protocol -----------------------------------------------------------------------------

    def acquire(self) -> StoreLock:
        """Take the lock (the store's folder must exist), taking over a stale one with a warning.

        Raises:
            StoreLockedError: another live process (or one on another host) holds it.
        """
        if self.held:
            return self
        record = self._new_record()
        data = json.dumps(record, indent=1).encode()
        for _ in range(5):
            if self._create(data):
                self.record = record
                return self
            holder = self._read()
            if holder is None:
                continue  # released in between: try again
            if holder and holder_is_running(holder) is False:
                if self._remove_if(holder.get("token")):
                    logger.warning(
                        "%s was left by pid %s on %s (since %s), which is no longer running; taking the lock over",
                        self.display, holder.get("pid"), holder.get("host"), holder.get("since"),
                    )
                continue
            raise StoreLockedError(self._held_line(holder))
        raise StoreLockedError(self._held_line(self._read() or {}))

    def _held_line(self, holder: dict) -> str:
        if not holder:
            return (
                f"{self.location} is locked by another writer ({self.display} holds no valid lock record); "
                f"{locked_without_record(self.display)}"
            )
        return (
            f"{self.location} is being written by another hapose process (pid {holder.get('pid')} on "
            f"{holder.get('host')}, since {holder.get('since')}); {locked_by_holder(self.display)}"
        )

    def release(self) -> None:
        """Give the lock back (nothing when it is not held)."""
        if self.record is None:
            return
        token, self.record = self.record["token"], None
        try:
            if not self._remove_if(token):
                logger.warning("%s was no longer this process's lock when released; left as it is", self.display)
        except OSError as exc:
            logger.warning("could not remove the lock %s (%s)", self.display, exc)

    def __enter__(self) -> StoreLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
