"""A results folder's identity and ownership: config hashes, locks, atomic files.

A run folder belongs to one configuration, named by [`config_hash`][gp_rhc.integrity.config_hash]
(the SHA-256 of
its canonical JSON). Every cached artefact in it (``checkpoint.pt``, ``oracle.pt``,
``played/*.json``, ``summary.json``, ``audit/constants.json``) carries that hash and is
rejected when it does not match, so a reused folder can never mix two runs. One process
at a time owns a folder through [`FolderLock`][gp_rhc.integrity.FolderLock] (``.lock``: pid, host
and start time;
a lock whose process is gone on this host is stale and taken over). Files are replaced by
writing a temporary file and renaming it
([`atomic_write_text`][gp_rhc.integrity.atomic_write_text],
[`atomic_save`][gp_rhc.integrity.atomic_save]),
so a kill leaves either the old file or the new one, never half of one.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import socket
import time
import zipfile
from pathlib import Path

import torch

LOCK_NAME = ".lock"


class IntegrityError(ValueError):
    """A results folder, or a file in it, is not what the command was asked to continue.

    A ``ValueError``, so the command line prints it as one line without a traceback.
    """


def canonical_json(data: dict) -> str:
    """``data`` as JSON with sorted keys and no spaces: the text that is hashed."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def config_hash(config: dict) -> str:
    """The identity of a run: SHA-256 (hex) of its config dict's canonical JSON.

    Args:
        config: ``RunConfig.to_dict()`` (any JSON-serialisable dict).

    Returns:
        64 hexadecimal digits.
    """
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()


def text_checksum(lines: list[str]) -> str:
    """SHA-256 (hex) of the lines joined by newlines: the ledger rows a checkpoint covers."""
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    tmp = _tmp_path(path)
    with open(tmp, "w", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def atomic_save(obj, path: str | Path) -> None:
    """``torch.save`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    tmp = _tmp_path(path)
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_artifact(path: str | Path, what: str, expected_hash: str | None = None) -> dict:
    """Load a ``torch.save``d record and check that it belongs to the run ``expected_hash``.

    Args:
        path: the file (``checkpoint.pt``, ``oracle.pt``, ``played/episode_0003.pt``).
        what: a few words for the messages ("the checkpoint").
        expected_hash: the run's [`config_hash`][gp_rhc.integrity.config_hash]; ``None``
            skips the check.

    Returns:
        The record (a dict).

    Raises:
        IntegrityError: the file is truncated or not a record of this library, or it
            belongs to another configuration; the message names the file and the fix.
    """
    path = Path(path)
    try:
        record = torch.load(path, weights_only=False)
    except (OSError, EOFError, RuntimeError, pickle.UnpicklingError, zipfile.BadZipFile) as err:
        raise IntegrityError(
            f"{path} ({what}) is corrupt or truncated ({type(err).__name__}: {err}); "
            "rerun with --overwrite to start this run afresh"
        ) from None
    if not isinstance(record, dict):
        raise IntegrityError(f"{path} ({what}) is not a gp-rhc record; rerun with --overwrite")
    if expected_hash is not None and record.get("config_hash") != expected_hash:
        raise IntegrityError(
            f"{path} ({what}) belongs to another configuration (config hash "
            f"{str(record.get('config_hash'))[:12]} here, {expected_hash[:12]} expected); "
            "rerun with --overwrite to clear the folder"
        )
    return record


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


class FolderLock:
    """An exclusive lock on a results folder: ``folder/.lock`` holds the owner's pid,
    host and start time.

    The lock file is created with ``O_EXCL``, so two processes can never both hold it. A
    lock left by a process that no longer exists on this host is stale and is taken
    over; a live owner (or one on another host, which cannot be checked) is an
    [`IntegrityError`][gp_rhc.integrity.IntegrityError] that names it.

    Example:
        >>> with FolderLock(out):
        ...     run_episodes()
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.held = False

    def _owner(self) -> dict | None:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None

    def acquire(self) -> FolderLock:
        """Take the lock (taking over a stale one) or raise
        [`IntegrityError`][gp_rhc.integrity.IntegrityError]."""
        me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self._owner()
                if owner is None:  # being written this instant, or garbage: look again
                    time.sleep(0.05)
                    owner = self._owner()
                stale = (
                    owner is None
                    or owner.get("host") == me["host"]
                    and not _pid_alive(int(owner.get("pid", -1)))
                )
                if not stale:
                    raise IntegrityError(
                        f"results folder {self.folder} is in use by pid {owner['pid']} on "
                        f"{owner['host']} (since {time.ctime(owner.get('since', 0))}); wait for "
                        f"it, or delete {self.path} if that process is gone"
                    ) from None
                self.path.unlink(missing_ok=True)  # stale: its owner died
                continue
            with os.fdopen(fd, "w") as fh:
                json.dump(me, fh)
            self.held = True
            return self
        raise IntegrityError(f"could not take the lock {self.path}; delete it if no run uses it")

    def release(self) -> None:
        """Remove the lock file if this process holds it."""
        if self.held:
            owner = self._owner()
            if owner is not None and owner.get("pid") == os.getpid():
                self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
