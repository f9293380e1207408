"""The inbox: a folder per pipeline where new log files land until they are labelled.

```
<inbox>/*.parquet                waiting: log files in the data contract (rewards optional)
<inbox>/_ingested/               taken into a version of the labelled dataset, or copies of one
<inbox>/_quarantine/<name>       refused, next to <name>.reason.json saying why
```

Only whole files may appear under a waiting name: `push` copies into a hidden
temporary file and renames it, and other writers should do the same (names that
start with `.` or `_` are never taken, as Parquet writers use them for files in
progress).  A file is known by the sha256 of its bytes, not by its name.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

from otpipe.io import atomic_path, file_sha256, write_text_atomic

INGESTED_DIR = "_ingested"
QUARANTINE_DIR = "_quarantine"
REASON_SUFFIX = ".reason.json"


def _free_name(folder: Path, name: str, sha256: str) -> Path:
    """`folder/name`, or `folder/<stem>-<sha8><suffix>` when another file has that name."""
    target = folder / name
    if not target.exists():
        return target
    stem, suffix = Path(name).stem, Path(name).suffix
    for n in range(1000):
        candidate = folder / f"{stem}-{sha256[:8]}{f'-{n}' if n else ''}{suffix}"
        if not candidate.exists():
            return candidate
    raise FileExistsError(f"{folder}: no free name for {name}")


@dataclasses.dataclass(frozen=True)
class Inbox:
    root: Path

    def __post_init__(self):
        object.__setattr__(self, "root", Path(self.root))

    @property
    def ingested_dir(self) -> Path:
        return self.root / INGESTED_DIR

    @property
    def quarantine_dir(self) -> Path:
        return self.root / QUARANTINE_DIR

    def pending(self) -> list[Path]:
        """The waiting files, sorted by name (the order they are taken in)."""
        if not self.root.is_dir():
            return []
        return sorted(p for p in self.root.glob("*.parquet") if p.is_file() and not p.name.startswith((".", "_")))

    def push(self, files: Iterable[str | os.PathLike]) -> list[Path]:
        """Copy `files` into the inbox, each appearing whole or not at all.

        A file already waiting under its name with the same content is not copied
        again; a different file under a taken name gets the content hash in its name.
        """
        sources = [Path(f) for f in files]
        for source in sources:
            if not source.is_file():
                raise FileNotFoundError(f"{source}: no such file")
            if source.suffix != ".parquet":
                raise ValueError(f"{source}: log files must be Parquet files named *.parquet")
        self.root.mkdir(parents=True, exist_ok=True)
        landed = []
        for source in sources:
            sha = file_sha256(source)
            name = source.name.lstrip("._") or f"{sha[:16]}.parquet"
            waiting = self.root / name
            if waiting.is_file() and file_sha256(waiting) == sha:
                landed.append(waiting)
                continue
            target = _free_name(self.root, name, sha)
            with atomic_path(target) as tmp:
                shutil.copyfile(source, tmp)
            landed.append(target)
        return landed

    def quarantine(self, file: Path, reason: str, sha256: str | None = None) -> Path:
        """Move a refused file out of the way, its reason written first (so a crash
        in between leaves the file waiting, to be refused again)."""
        sha256 = sha256 or file_sha256(file)
        self.quarantine_dir.mkdir(parents=True, exist_ok=True)
        target = _free_name(self.quarantine_dir, file.name, sha256)
        record = {
            "file": file.name,
            "sha256": sha256,
            "reason": reason,
            "quarantined_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        }
        write_text_atomic(target.with_name(target.name + REASON_SUFFIX), json.dumps(record, indent=2) + "\n")
        os.replace(file, target)
        return target

    def archive(self, file: Path, sha256: str | None = None) -> Path:
        """Move a file whose episodes are in the labelled dataset out of the waiting set."""
        self.ingested_dir.mkdir(parents=True, exist_ok=True)
        target = _free_name(self.ingested_dir, file.name, sha256 or file_sha256(file))
        os.replace(file, target)
        return target

    def quarantined(self) -> list[dict]:
        """The reason records of every quarantined file, oldest first."""
        if not self.quarantine_dir.is_dir():
            return []
        records = [json.loads(p.read_text()) | {"path": str(p)[: -len(REASON_SUFFIX)]} for p in self.quarantine_dir.glob(f"*{REASON_SUFFIX}")]
        return sorted(records, key=lambda r: r["quarantined_at"])


class InboxWatcher:
    """Reports each waiting file once, as soon as it has not changed between two polls.

    For files that other tools drop into the inbox without the rename dance: a file
    still being written changes size or modification time between polls and is
    reported only when it stops.  A file that is replaced is reported again.
    """

    def __init__(self, inbox: Inbox):
        self.inbox = inbox
        self._last: dict[Path, tuple[int, int]] = {}
        self._reported: dict[Path, tuple[int, int]] = {}

    def poll(self) -> list[Path]:
        now = {}
        for path in self.inbox.pending():
            try:
                stat = path.stat()
            except FileNotFoundError:  # taken or moved meanwhile
                continue
            now[path] = (stat.st_size, stat.st_mtime_ns)
        settled = [p for p, sig in now.items() if self._last.get(p) == sig and self._reported.get(p) != sig]
        self._reported = {p: sig for p, sig in self._reported.items() if p in now}
        self._reported.update((p, now[p]) for p in settled)
        self._last = now
        return settled
