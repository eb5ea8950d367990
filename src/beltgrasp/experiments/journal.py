"""A sweep's journal, ``episodes.jsonl``: one record per finished episode, kept through kills and power cuts.

Guarantees:

- Each record is one line written with one ``write`` on a file opened for appending, then fsync'ed
  (and the folder too when the file is new), so a record on disk stays there.
- Only one sweep writes a folder at a time: the journal holds an exclusive lock on the file while open.
- On opening, a last line cut short by a kill or power cut (it does not parse) is dropped with a
  warning naming the file and the bytes dropped; that episode counts as not run and runs again. A
  complete last record that only lacks its newline is kept and its newline written.
- A line that does not parse anywhere else, or one that parses but is not an episode record, cannot
  be a cut write: it is an :class:`~beltgrasp.errors.InputDataError` naming the file and line, never
  skipped silently.
- No key is written twice: :meth:`Journal.append` refuses a record whose key the journal already
  holds, except a retry of an episode whose latest record is a crash when the journal was opened
  with ``retry_crashed`` (the newer record then wins, as
  :func:`beltgrasp.experiments.metrics.latest_records` reads the file), and only once per run.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from beltgrasp.errors import BeltgraspError, ConfigError, InputDataError
from beltgrasp.experiments.metrics import record_key

log = logging.getLogger(__name__)


class DuplicateRecordError(BeltgraspError, ValueError):
    """A record for an episode key the journal already holds (a sweep must skip finished episodes)."""


def json_default(o: object) -> Any:
    """JSON for the non-JSON values records may hold: NumPy arrays and scalars, paths."""
    if isinstance(o, np.ndarray | np.generic):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"a value of type {type(o).__name__} in an episode record is not JSON: {o!r}")


def encode_record(record: dict[str, Any]) -> bytes:
    """The journal line of ``record``: compact JSON (ASCII, so no newline inside) plus ``\\n``.

    Raises:
        TypeError: the record holds a value JSON cannot represent.
    """
    return (json.dumps(record, default=json_default) + "\n").encode("ascii")


def is_episode_record(value: object) -> bool:
    """Whether a parsed line is an episode record (a dict with a scenario id and a numeric speed)."""
    return (
        isinstance(value, dict)
        and isinstance(value.get("scenario"), str)
        and isinstance(value.get("speed_cm_s"), int | float)
        and not isinstance(value.get("speed_cm_s"), bool)
    )


class Journal:
    """``episodes.jsonl`` of one sweep folder, opened for resuming and appending (a context manager).

    Args:
        path: the journal file (created with its folder if missing).
        retry_crashed: allow one new record per key whose latest record is a crash.

    Attributes:
        path: the file.
        records: every record in the file, in file order (those appended since opening included).

    Raises:
        ConfigError: another process (another sweep) holds the journal open.
        InputDataError: a line other than the last does not parse, or a line parses but is not an
            episode record.
    """

    def __init__(self, path: Path, retry_crashed: bool = False) -> None:
        self.path = path
        self.retry_crashed = retry_crashed
        path.parent.mkdir(parents=True, exist_ok=True)
        created = not path.exists()
        self._f = path.open("a+b", buffering=0)
        try:
            try:
                fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError as exc:
                raise ConfigError(
                    f"{path} is open in another sweep: wait for it to finish or use another --out"
                ) from exc
            if created:
                _fsync_dir(path.parent)
            self.records: list[dict[str, Any]] = self._read_and_repair()
        except BaseException:
            self._f.close()
            raise
        self._latest: dict[str, dict[str, Any]] = {record_key(r): r for r in self.records}
        self._written: set[str] = set()

    def _read_and_repair(self) -> list[dict[str, Any]]:
        """Parse the file; drop a cut-short last line, end a complete last record with its newline."""
        self._f.seek(0)
        data = self._f.read()
        lines = data.split(b"\n")
        tail = lines.pop()  # the bytes after the last newline: b"" when the file ends with one
        if tail.strip():
            lines.append(tail)
        last = max((n for n, line in enumerate(lines) if line.strip()), default=-1)
        records: list[dict[str, Any]] = []
        start = 0  # offset of line n in the file
        for n, line in enumerate(lines):
            record = _parse(line)
            if record is not None:
                records.append(record)
            elif n == last and not _is_json(line):
                self._drop_tail(start, len(data) - start)  # a write cut short: its episode runs again
                return records
            elif line.strip():
                since = "it is complete JSON" if n == last else "it is not the last line"
                raise InputDataError(
                    f"{self.path} line {n + 1} is corrupt: {_why(line)}. As {since}, it is not a write "
                    f"cut short by a kill, and the records around it are intact. Fix or delete that line "
                    f"(its episode then runs again) and resume, or start a new --out folder."
                )
            start += len(line) + 1
        if tail.strip():  # a complete last record, killed between its text and its newline
            log.info("%s: the last record lacked its newline; added it", self.path)
            self._write_all(b"\n")
            os.fsync(self._f.fileno())
        return records

    def _drop_tail(self, offset: int, n_bytes: int) -> None:
        log.warning(
            "%s: dropped a cut-short last line (%d bytes, not a complete record) left by a run killed "
            "mid-write; its episode will run again",
            self.path,
            n_bytes,
        )
        self._f.truncate(offset)
        os.fsync(self._f.fileno())

    def latest(self, key: str) -> dict[str, Any] | None:
        """The last record written for episode ``key``, or None."""
        return self._latest.get(key)

    def finished_keys(self) -> set[str]:
        """Keys a resumed sweep must not run again: all, less the crashed ones with ``retry_crashed``."""
        return {k for k, r in self._latest.items() if not (self.retry_crashed and r.get("crashed"))}

    def append(self, record: dict[str, Any]) -> None:
        """Write ``record`` as one line, then fsync it.

        Raises:
            DuplicateRecordError: the journal already holds the record's key (and this is not a
                permitted retry of a crash); nothing is written.
            TypeError: the record holds a value JSON cannot represent; nothing is written.
        """
        key = record_key(record)
        previous = self._latest.get(key)
        if key in self._written or (
            previous is not None and not (self.retry_crashed and previous.get("crashed"))
        ):
            raise DuplicateRecordError(
                f"{self.path} already holds a record for {key}; a sweep appends each episode once"
            )
        self._write_all(encode_record(record))
        os.fsync(self._f.fileno())
        self.records.append(record)
        self._latest[key] = record
        self._written.add(key)

    def _write_all(self, data: bytes) -> None:
        # O_APPEND: every write lands at the end; a regular file takes it in one write, the loop is for
        # the rare short write (a signal, a full disk reported late).
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            if not n:
                raise OSError(f"could not write to {self.path}")
            view = view[n:]

    def close(self) -> None:
        """Release the lock and close the file."""
        self._f.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _parse(line: bytes) -> dict[str, Any] | None:
    """The record on ``line``, or None when it is blank, not JSON or not an episode record."""
    if not line.strip():
        return None
    try:
        value = json.loads(line)
    except ValueError:  # JSONDecodeError, or bytes that are not UTF-8
        return None
    return value if is_episode_record(value) else None


def _is_json(line: bytes) -> bool:
    try:
        json.loads(line)
    except ValueError:
        return False
    return True


def _why(line: bytes) -> str:
    """Why ``line`` is not a record, for the error message."""
    try:
        json.loads(line)
    except json.JSONDecodeError as exc:
        return f"not valid JSON ({exc.msg} at column {exc.colno})"
    except ValueError:
        return "not UTF-8 text"
    return "valid JSON, but not an episode record (no scenario id or no numeric speed_cm_s)"


def _fsync_dir(folder: Path) -> None:
    """Make a new file's directory entry durable."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
