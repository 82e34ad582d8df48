"""Where numba caches the compiled kernels: a folder named by the kernels' sources.

The lowest floor (it imports nothing of the package but ``paths``): ``opal_explore/__init__.py``
calls :func:`configure_cache` before any kernel is defined. Importing this module does nothing;
calling :func:`configure_cache` points numba at ``<root>/numba-<source key>`` and guards numba's
cache writes. numba's own cache checks only the file a kernel is defined in, so an edit of a
helper it calls from another file would silently run old code; a new hash is a new folder. A
folder that cannot be written is replaced by a temporary one for the process, and
:data:`CACHE_NOTE` says so in one line. Compiling the kernels before a mission (the warm-up) and
removing the folders of older sources are the top floor's (``opal_explore.warmup``).
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
import tempfile
from pathlib import Path

import numba
from numba.core import caching

from opal_explore.paths import cache_dir

PACKAGE = Path(__file__).resolve().parent
KEEP_FOLDERS = 3  # kernel folders of other sources kept beside the current one (other checkouts)

CACHE_NOTE: str | None = None  # one line when the kernel cache is not the usual folder
_state: dict[str, Path | None] = {"dir": None}

_DEFINES_KERNEL = re.compile(r"^\s*@njit\b", re.MULTILINE)


def kernel_sources() -> list[Path]:
    """The package's source files that define compiled kernels (a line decorated with njit):
    what numba compiles comes from these alone (code that only calls a kernel is not part of
    it, nor is this module, whose edits would otherwise recompile everything)."""
    return sorted(p for p in PACKAGE.rglob("*.py")
                  if _DEFINES_KERNEL.search(p.read_text(encoding="utf-8")))


def source_key() -> str:
    """A hash of numba's version and every kernel source: the name of the cache subfolder."""
    h = hashlib.sha256(f"numba {numba.__version__}; python {sys.version_info[:2]}".encode())
    for p in kernel_sources():
        h.update(p.relative_to(PACKAGE).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _writable(folder: Path) -> str | None:
    """None if ``folder`` can be created and written, else why not (one line)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    return None


def configure_cache() -> Path:
    """Point numba's cache at ``<root>/numba-<source key>`` and return it. The root is
    ``$NUMBA_CACHE_DIR`` if set, else ``<user cache folder>/kernels``; a root that cannot be
    written gives a temporary folder for this process (and :data:`CACHE_NOTE`)."""
    global CACHE_NOTE
    user_root = os.environ.get("NUMBA_CACHE_DIR")
    root = Path(user_root).expanduser() if user_root else cache_dir() / "kernels"
    folder = root / f"numba-{source_key()}"
    why = _writable(folder)
    if why is not None:
        folder = Path(tempfile.mkdtemp(prefix="opal-kernels-"))
        CACHE_NOTE = (f"kernel cache {root} is not writable ({why}): compiling for this run only "
                      f"(set NUMBA_CACHE_DIR to a writable folder to keep the kernels)")
    numba.config.CACHE_DIR = str(folder)
    _state["dir"] = folder
    _guard_cache_writes()
    return folder


def prune_other_folders() -> None:
    """Remove the cache root's ``numba-*`` folders of other sources but the
    :data:`KEEP_FOLDERS` most recently used (a cold warm-up calls it: a new folder was filled)."""
    keep = cache_folder()
    if not keep.name.startswith("numba-"):  # a temporary folder for this process: nothing beside it is ours
        return
    try:
        old = sorted((p for p in keep.parent.glob("numba-*") if p != keep and p.is_dir()),
                     key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    import shutil

    for p in old[KEEP_FOLDERS:]:
        shutil.rmtree(p, ignore_errors=True)


def _guard_cache_writes() -> None:
    """A cache write that fails (disk full, folder removed) costs the cache entry, not the run:
    the kernel is still compiled in memory, and :data:`CACHE_NOTE` says so once."""
    original = caching.Cache.save_overload
    if getattr(original, "_opal_guarded", False):
        return

    def save_overload(self, sig, data):
        global CACHE_NOTE
        try:
            return original(self, sig, data)
        except OSError as exc:
            if CACHE_NOTE is None:
                CACHE_NOTE = (f"kernel cache {numba.config.CACHE_DIR} could not be written "
                              f"({exc.strerror or exc}): kernels compiled for this run only")
            return None

    save_overload._opal_guarded = True  # type: ignore[attr-defined]
    caching.Cache.save_overload = save_overload


def cache_folder() -> Path:
    """The folder the kernels are cached in (set by :func:`configure_cache`)."""
    folder = _state["dir"]
    assert isinstance(folder, Path)
    return folder
