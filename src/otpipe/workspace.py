"""The workspace root, `$OTPIPE_HOME` (default `.otpipe/` in the working directory).

Everything otpipe writes on its own account lives below it: download caches,
generated datasets, Prefect results, the MLflow store.
"""

from __future__ import annotations

import os
from pathlib import Path


def home() -> Path:
    return Path(os.environ.get("OTPIPE_HOME") or Path.cwd() / ".otpipe").absolute()


def subdir(*parts: str) -> Path:
    path = home().joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path


def downloads_dir() -> Path:
    return subdir("cache", "downloads")


def datasets_dir() -> Path:
    return subdir("datasets")
