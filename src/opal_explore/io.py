"""Atomic file and run-folder writing, and the saved-map format.

A reader (a sweep, a report, a user's shell) must never see a half-written file or run folder:
every file is written to a temporary name in its own folder, fsynced and renamed into place;
a run folder is staged beside its final place and renamed in one step when the run succeeds.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import shutil
import tempfile
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from opal_explore.errors import OpalInputError
from opal_explore.grid import GridSpec

MAP_FORMAT_VERSION = 1


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: not every platform opens folders)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OpalInputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OpalInputError(f"cannot write {path}: {exc.strerror or exc}") from exc
        raise
    _fsync_dir(folder)


def cache_savez(path: str | Path, **arrays) -> Path | None:
    """``np.savez_compressed(path, **arrays)`` for a cache entry, atomically (temporary file,
    then ``os.replace``); None, with nothing left behind, when the folder cannot be written (a
    cache that cannot be kept costs the entry, not the run)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem[:16]}.", suffix=".tmp", dir=path.parent)
    except OSError:
        return None
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        return None
    return path


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of a uint8 (H, W, 3) image (Pillow, which matplotlib brings): the same image
    gives the same bytes, which the language-model answer cache relies on."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def atomic_write_text(path: str | Path, text: str) -> None:
    """UTF-8 text, written atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data from numpy scalars/arrays, tuples, sets, paths, dataclasses and containers.

    Non-finite floats (NaN, ±inf) become ``None`` (JSON null): strict JSON has no NaN, and a
    metric that could not be computed is better read as missing than as a number.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {_json_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        return [to_jsonable(v) for v in items]
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def _json_key(key: Any) -> str:
    if isinstance(key, str):
        return key
    if isinstance(key, (bool, np.bool_)):
        return "true" if key else "false"
    if isinstance(key, (int, np.integer)):
        return str(int(key))
    if isinstance(key, (float, np.floating)):
        return repr(float(key))
    if isinstance(key, Path):
        return str(key)
    raise TypeError(f"cannot use {type(key).__name__} as a JSON key")


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Strict JSON (indent 2, no NaN), numpy types converted by :func:`to_jsonable`."""
    text = json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
    atomic_write_text(path, text + "\n")


def write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """A CSV table with one header line, written atomically; every row must match the header."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(header))
    for n, row in enumerate(rows):
        row = list(row)
        if len(row) != len(header):
            raise ValueError(f"{path}: row {n} has {len(row)} values for {len(header)} columns")
        writer.writerow([_csv_cell(v) for v in row])
    atomic_write_text(path, buf.getvalue())


def _csv_cell(value: Any) -> Any:
    if isinstance(value, (np.floating, float)):
        return repr(float(value))  # shortest round-tripping form; nan/inf as "nan"/"inf"
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _absolute(path: Path) -> Path:
    """Absolute path with ``.`` and ``..`` collapsed (symlinks kept), so ``name`` is never empty."""
    return Path(os.path.abspath(path))


def check_writable(out_dir: str | Path) -> None:
    """Fail early, in one line, when a run folder could not be written at ``out_dir``.

    Creates the parent folder if needed and proves it writable with a throw-away file
    (``os.access`` lies for root and on some network file systems).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OpalInputError(f"output folder {out} exists and is not a folder")
    full = _absolute(out)
    here = Path.cwd().resolve()
    if full.resolve() in (Path(full.anchor), Path.home().resolve(), here, *here.parents):
        raise OpalInputError(f"output folder {out} would replace {full.resolve()}: choose a new folder")
    parent = full.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OpalInputError(f"cannot create the folder {parent} for {out}: {exc.strerror or exc}") from exc
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=f".{out.name}.probe-")
    except OSError as exc:
        raise OpalInputError(f"cannot write into {parent} for {out}: {exc.strerror or exc}") from exc
    os.close(fd)
    os.unlink(probe)


class RunFolder:
    """Stage a run folder beside ``out_dir`` and move it into place only when the body succeeds.

    ``with RunFolder(out) as stage: ...`` writes into ``stage``
    (``<parent>/.<name>.partial-<pid>-<random>``). On clean exit the stage becomes ``out``
    (an existing ``out`` is moved aside, replaced, then deleted); on any exception the stage is
    removed and ``out`` is left as it was.
    """

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.stage: Path | None = None

    def __enter__(self) -> Path:
        check_writable(self.out_dir)
        parent = _absolute(self.out_dir).parent
        prefix = f".{self.out_dir.name}.partial-{os.getpid()}-"
        self.stage = Path(tempfile.mkdtemp(dir=parent, prefix=prefix))
        return self.stage

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        stage, self.stage = self.stage, None
        if stage is None:
            return False
        if exc_type is not None:
            shutil.rmtree(stage, ignore_errors=True)
            return False
        try:
            self._move_into_place(stage)
        except BaseException:
            shutil.rmtree(stage, ignore_errors=True)
            raise
        return False

    def _move_into_place(self, stage: Path) -> None:
        out = _absolute(self.out_dir)
        parent = out.parent
        old: Path | None = None
        if out.is_dir() and not out.is_symlink():
            # A fresh unique name to park the old run under until the new one is in place.
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.old-{os.getpid()}-"))
            os.rename(out, old / "run")
        elif out.exists() or out.is_symlink():
            raise OpalInputError(f"output folder {self.out_dir} exists and is not a folder")
        try:
            os.rename(stage, out)
        except OSError as exc:
            if old is not None:
                os.rename(old / "run", out)
                shutil.rmtree(old, ignore_errors=True)
            raise OpalInputError(f"cannot move the run into {self.out_dir}: {exc.strerror or exc}") from exc
        _fsync_dir(parent)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def save_map(path: str | Path, grid: GridSpec, state: np.ndarray,
             logodds: np.ndarray | None = None) -> None:
    """The final map as a compressed .npz: ``state`` (uint8, grid.shape), grid geometry, log-odds."""
    state = np.asarray(state)
    if state.size != grid.size:
        raise ValueError(f"map state has {state.size} voxels, grid {grid.shape} has {grid.size}")
    arrays: dict[str, np.ndarray] = {
        "format_version": np.array(MAP_FORMAT_VERSION, dtype=np.int64),
        "state": state.astype(np.uint8, copy=False).reshape(grid.shape),
        "origin": np.asarray(grid.origin, dtype=np.float64),
        "resolution": np.array(grid.resolution, dtype=np.float64),
        "shape": np.asarray(grid.shape, dtype=np.int64),
    }
    if logodds is not None:
        logodds = np.asarray(logodds)
        if logodds.size != grid.size:
            raise ValueError(f"map log-odds has {logodds.size} voxels, grid has {grid.size}")
        arrays["logodds"] = logodds.astype(np.float32, copy=False).reshape(grid.shape)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_map(path: str | Path) -> tuple[GridSpec, np.ndarray, np.ndarray | None]:
    """Read a map written by :func:`save_map`: ``(grid, state (grid.shape), logodds or None)``."""
    path = Path(path)
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise OpalInputError(f"map file {path}: not a saved map (a single array, not an .npz)")
        with loaded as data:
            missing = [k for k in ("state", "origin", "resolution", "shape") if k not in data.files]
            if missing:
                raise OpalInputError(f"map file {path}: not a saved map (missing {', '.join(missing)})")
            shape = tuple(int(v) for v in data["shape"])
            grid = GridSpec(tuple(float(v) for v in data["origin"]),  # type: ignore[arg-type]
                            float(data["resolution"]), shape)  # type: ignore[arg-type]
            state = np.asarray(data["state"], dtype=np.uint8)
            logodds = np.asarray(data["logodds"], dtype=np.float32) if "logodds" in data.files else None
    except OpalInputError:
        raise
    except OSError as exc:
        raise OpalInputError(f"map file {path}: {exc.strerror or exc}") from exc
    except (ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise OpalInputError(f"map file {path}: not a saved map ({exc})") from exc
    if state.shape != shape or (logodds is not None and logodds.shape != shape):
        raise OpalInputError(f"map file {path}: arrays do not match the grid shape {shape}")
    return grid, state, logodds
