"""Artifacts shared between runs (the pretrained encoder, behaviour-cloning controllers),
stored under ``<runs_root>/artifacts/<kind>/<key>/`` with the key a hash of the config that
produced them, so that the same config finds the artifact again and a different one builds its own.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def artifact_key(identity: dict[str, Any]) -> str:
    """16 hex digits of the SHA-256 of the canonical JSON of ``identity``."""
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def artifact_dir(runs_root: Path, kind: str, identity: dict[str, Any]) -> Path:
    return Path(runs_root) / "artifacts" / kind / artifact_key(identity)


def write_identity(directory: Path, identity: dict[str, Any]) -> None:
    """Record what an artifact was built from, next to it (``identity.json``)."""
    directory.mkdir(parents=True, exist_ok=True)
    tmp = directory / "identity.json.tmp"
    tmp.write_text(json.dumps(identity, sort_keys=True, indent=2, default=str))
    os.replace(tmp, directory / "identity.json")


@contextmanager
def artifact_lock(directory: Path) -> Iterator[None]:
    """Hold an exclusive lock on the artifact at ``directory`` (a ``<key>.lock`` file beside it).

    Parallel jobs of a sweep often need the same artifact (every budget of one seed shares its
    encoder): the first builds it while the others wait here, then find it built. ``flock``
    works between processes of one machine and on most local and cluster file systems; on
    an NFS mount without lock support, build the artifacts first with one job.
    """
    directory.parent.mkdir(parents=True, exist_ok=True)
    with open(directory.with_name(directory.name + ".lock"), "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
