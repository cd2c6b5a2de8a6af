"""Result files: written whole or not at all."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import ConfigurationError


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json(path: Path, data) -> Path:
    """Write ``data`` as strict JSON to ``path`` atomically (temp file + rename); NaN and
    infinite numbers, which strict parsers reject, are written as null. Returns the path."""
    text = json.dumps(_finite(data), indent=2, default=_default, allow_nan=False) + "\n"
    return atomic_write(path, text.encode())


def _finite(obj):
    """``obj`` with every non-finite float (also inside arrays) replaced by None."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, (float, np.floating)) and not math.isfinite(obj):
        return None
    return obj


def write_text(path: Path, text: str) -> Path:
    """A text file (report.md, study.md, ...) written whole or not at all."""
    return atomic_write(path, text.encode())


def write_npz(path: Path, **arrays) -> Path:
    """Compressed .npz of ``arrays``, written atomically."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write(path, buf.getvalue())


def write_result(folder: Path, figures: dict, status: str = "ok", row: dict | None = None
                 ) -> Path:
    """A finished run's result.json: its figures (the resolved scenario among them), status
    and its table row (tables are rebuilt from the run folders); the one writer of a run's
    result."""
    return write_json(Path(folder) / "result.json",
                      figures | {"status": status, "row": row or {"status": status}})


def check_writable(folder: Path) -> None:
    """Refuse an output folder that cannot be written, before any work: ConfigurationError
    naming the folder and why. Creates the folder."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-check.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigurationError(f"--out {folder}: expected a writable folder, got "
                                 f"{exc.strerror or exc}") from None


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
