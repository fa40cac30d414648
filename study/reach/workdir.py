"""The run's work files: a chunked file store with atomic renames (``OUT/partial/``).

Every stage of :mod:`study.reach.compute` writes its result as one ``.npz`` file (a stage of
waves: after each wave), written to a temporary name and renamed over the final one
(``os.replace``, atomic on POSIX), so a kill leaves either the old file or the new one, never
half of one.  ``meta.json`` holds the run's settings; a rerun with other settings is refused
(:class:`ReachError`) instead of mixing two maps.  The folder is removed when the run ends
(``keep=True`` keeps it).

Why not the sweeps' SQLite row store (:mod:`study.engine.store`): its rows are JSON dicts, one per
job, and this map's results are arrays (a configuration per (voxel, orientation) pair: over a
million rows of n floats for panda at 5 cm x 50 orientations), which as JSON text would be
several times larger and slower to write and read than ``.npz`` chunks.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np


#: the folder of the work files inside the output folder
WORK_FOLDER = "partial"


class ReachError(ValueError):
    """Bad input to the reachability map (arm, voxel, orientations, samples, folder), named."""


class WorkDir:
    def __init__(self, folder: Path, settings: dict[str, Any]):
        self.path = Path(folder) / WORK_FOLDER
        if self.path.exists() and not self.path.is_dir():
            raise ReachError(f"{self.path} exists and is not a folder")
        self.path.mkdir(parents=True, exist_ok=True)
        meta = self.path / "meta.json"
        if meta.is_file():
            try:
                old = json.loads(meta.read_text())
            except json.JSONDecodeError as exc:
                raise ReachError(f"{meta} is not JSON ({exc}); remove {self.path} to start over") from exc
            if old != settings:
                diff = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
                raise ReachError(f"{self.path} holds a run with other settings ({', '.join(diff)}: "
                                 f"{[old.get(k) for k in diff]} there, {[settings.get(k) for k in diff]} "
                                 f"now); remove it (or pass --fresh) to start over")
        else:
            self._atomic(meta, lambda fh: fh.write(json.dumps(settings, sort_keys=True).encode()))

    def _atomic(self, path: Path, write: Any) -> None:
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        try:
            with tmp.open("wb") as fh:
                write(fh)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def file(self, name: str) -> Path:
        return self.path / f"{name}.npz"

    def save(self, name: str, **arrays: np.ndarray) -> None:
        self._atomic(self.file(name), lambda fh: np.savez(fh, **arrays))

    def load(self, name: str) -> dict[str, np.ndarray] | None:
        path = self.file(name)
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def remove(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)
