"""Result files: written whole or not at all."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json(path: Path, data) -> Path:
    """Write ``data`` as JSON to ``path`` atomically (temp file + rename); returns the path."""
    text = json.dumps(data, indent=2, default=_default, allow_nan=True) + "\n"
    return atomic_write(path, text.encode())


def write_npz(path: Path, **arrays) -> Path:
    """Compressed .npz of ``arrays``, written atomically."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write(path, buf.getvalue())


def write_result(folder: Path, figures: dict, status: str = "ok") -> Path:
    """A finished run's result.json: its figures (the resolved scenario among them) and
    status; the one writer of a run's result."""
    return write_json(Path(folder) / "result.json", figures | {"status": status})


def write_failure(folder: Path, scn, exc: Exception) -> dict:
    """A failed run's result.json (scenario, seed, status, error); returns its row cells."""
    write_json(Path(folder) / "result.json", {"scenario": scn.model_dump(mode="json"),
                                              "seed": scn.seed, "status": "failed",
                                              "error": str(exc)})
    return {"status": f"failed: {exc}"}


def write_csv(path: Path, rows: list[dict], columns=None) -> Path:
    """A CSV table of ``rows``, written atomically; ``columns`` default: the union of the rows'
    keys in first-seen order (keys outside ``columns`` are left out)."""
    columns = list(dict.fromkeys(k for r in rows for k in r)) if columns is None else columns
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return atomic_write(path, buf.getvalue().encode())


def atomic_write(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole or not at all (temp file in the folder + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())           # as open() would make it, not mkstemp's 0600
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def versions() -> dict:
    """Versions of the libraries whose numerics a result depends on."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for dist in ("eyesim", "numpy", "scipy", "open3d-cpu", "mujoco"):
        try:
            out[dist.replace("-cpu", "")] = version(dist)
        except PackageNotFoundError:
            out[dist] = None
    return out
