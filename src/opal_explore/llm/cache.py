"""A disk cache of model answers, so that a rerun reproduces every choice without a server.

The key is a SHA-256 over the model name, the sampling settings, the prompt text and the bytes of
every image, in order. One JSON file per answer (``<dir>/<key[:2]>/<key>.json``, written
atomically, so that parallel sweep workers can share the folder). What is stored is the
server's answer to a query: its reply (valid or not: the selector judges it), or a permanent
error (an HTTP 4xx other than 408 and 429, a response the SDK cannot read), so that a rerun
takes the same choices and the same fallbacks. A transient failure (a timeout, no connection,
HTTP 408, 429 or 5xx after the retries) is not stored: a rerun asks again (and, with no server,
falls back as ``offline``: the same NFP choice). Such failures stored by an earlier version are
asked again too when a client is there, and replayed as stored when not.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

from opal_explore.errors import OpalInputError
from opal_explore.io import atomic_write_json
from opal_explore.llm.base import ModelClient, ModelError, ModelReply, ModelRequest, transient

CACHE_VERSION = 1


def cache_key(model: str, request: ModelRequest) -> str:
    h = hashlib.sha256()
    h.update(f"opal-llm-cache v{CACHE_VERSION}\0{model}\0{request.temperature!r}\0"
             f"{request.max_output_tokens}\0".encode())
    for part in request.parts:
        if isinstance(part, bytes):
            h.update(b"\1image\0" + len(part).to_bytes(8, "little") + part)
        else:
            data = part.encode("utf-8")
            h.update(b"\1text\0" + len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def cache_has_entries(folder: str | Path, model: str | None = None) -> bool:
    """The folder holds an answer (of ``model``, when given: another model's answers replay
    nothing for this one)."""
    p = Path(folder)
    if not p.is_dir():
        return False
    for f in p.glob("*/*.json"):
        if model is None:
            return True
        try:
            entry = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(entry, dict) and entry.get("model") == model and entry.get("version") == CACHE_VERSION:
            return True
    return False


class CachedClient:
    """Answers from ``folder`` when it has them, else from ``inner`` (None: offline, a miss is an
    ``offline`` ModelError). ``hits``, ``misses`` count lookups."""

    def __init__(self, inner: ModelClient | None, folder: str | Path, model: str, provider: str,
                 base_url: str = "") -> None:
        self.inner = inner
        self.folder = Path(folder)
        self.model = model
        self.provider = provider
        self.base_url = base_url
        self.hits = 0
        self.misses = 0

    def path(self, key: str) -> Path:
        return self.folder / key[:2] / f"{key}.json"

    def complete(self, request: ModelRequest) -> ModelReply:
        key = cache_key(self.model, request)
        path = self.path(key)
        entry = self._read(path)
        if entry is not None and "error" in entry and self.inner is not None and transient(
                ModelError(entry["error"].get("kind", ""), "", entry["error"].get("status"))):
            entry = None  # a transient failure stored by an older version: asked again (offline: replayed)
        if entry is not None:
            self.hits += 1
            if "error" in entry:
                e = entry["error"]
                raise ModelError(e["kind"], e["message"], e.get("status"), latency_s=entry["latency_s"],
                                 attempts=entry.get("attempts", 1), cached=True)
            return ModelReply(text=entry["text"], prompt_tokens=entry.get("prompt_tokens"),
                              completion_tokens=entry.get("completion_tokens"),
                              latency_s=entry["latency_s"], attempts=entry.get("attempts", 1), cached=True)
        self.misses += 1
        if self.inner is None:
            raise ModelError("offline", "no model server, and the answer is not in the cache "
                             f"{self.folder}")
        base = {"version": CACHE_VERSION, "model": self.model, "provider": self.provider}
        try:
            reply = self.inner.complete(request)
        except ModelError as err:
            if not transient(err):  # the server's answer; a transient failure is asked again next time
                self._write(path, {**base, "error": {"kind": err.kind, "message": str(err),
                                                     "status": err.status},
                                   "latency_s": err.latency_s, "attempts": err.attempts})
            raise
        self._write(path, {**base, "text": reply.text, "prompt_tokens": reply.prompt_tokens,
                           "completion_tokens": reply.completion_tokens,
                           "latency_s": reply.latency_s, "attempts": reply.attempts})
        return reply

    def check(self, say: Callable[[str], None] | None = None) -> None:
        if self.inner is not None:
            self.inner.check(say)

    @staticmethod
    def _read(path: Path) -> dict | None:
        try:
            entry = json.loads(path.read_text())
        except (OSError, ValueError):
            return None  # absent, or unreadable: asked again and rewritten
        if not isinstance(entry, dict) or entry.get("version") != CACHE_VERSION or "latency_s" not in entry:
            return None
        return entry

    def _write(self, path: Path, entry: dict) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_json(path, entry)
        except (OSError, OpalInputError):
            pass  # a cache that cannot be written only costs the entry
