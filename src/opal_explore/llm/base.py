"""The one small interface every model client implements, and what both providers share.

A request is an ordered list of parts (text, PNG images); a reply is the model's text with its
token counts and latency. :class:`HttpModelClient` holds the retry loop (HTTP 429 and 5xx, with
exponential backoff) and the key redaction; a provider implements ``_send`` and ``_probe``.
No SDK is imported here: the decision layer may import this module.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from opal_explore.errors import OpalInputError

LLM_EXTRA_HINT = "pip install 'opal-explore[llm]'"


@dataclass(frozen=True)
class ModelRequest:
    """What the selector sends: text and PNG images (bytes), in the order the model reads them."""

    parts: tuple[str | bytes, ...]
    temperature: float = 0.0
    max_output_tokens: int = 512

    @property
    def images(self) -> list[bytes]:
        return [p for p in self.parts if isinstance(p, bytes)]

    @property
    def text(self) -> str:
        return "\n".join(p for p in self.parts if isinstance(p, str))


@dataclass
class ModelReply:
    text: str
    prompt_tokens: int | None = None  # as the server reports them (None: not reported)
    completion_tokens: int | None = None
    latency_s: float = 0.0  # wall time of the query, retries and backoff included
    attempts: int = 1
    cached: bool = False  # answered from the disk cache (latency_s is then the original one)


class ModelError(Exception):
    """A query that gave no reply: ``kind`` is timeout, http (a status), connection or offline."""

    def __init__(self, kind: str, message: str, status: int | None = None, latency_s: float = 0.0,
                 attempts: int = 1, cached: bool = False) -> None:
        super().__init__(message)
        self.kind = kind
        self.status = status
        self.latency_s = latency_s
        self.attempts = attempts
        self.cached = cached

    @property
    def reason(self) -> str:
        return f"{self.kind}: {self}"


class ModelClient(Protocol):
    provider: str
    model: str
    base_url: str

    def complete(self, request: ModelRequest) -> ModelReply:
        """The model's reply, or ModelError."""
        ...

    def check(self) -> None:
        """Before a mission: OpalInputError when the server cannot be reached or refuses the key."""
        ...


def redact(text: str, secret: str | None) -> str:
    """``text`` with every occurrence of the key replaced (error messages may echo requests)."""
    if secret and len(secret) >= 4:
        return text.replace(secret, "***")
    return text


def retryable(status: int | None) -> bool:
    return status is not None and (status == 429 or 500 <= status < 600)


class HttpModelClient:
    """Retries, timing and redaction around a provider's single request (``_send``)."""

    provider = "?"

    def __init__(self, model: str, base_url: str, api_key: str | None, timeout_s: float, retries: int,
                 backoff_s: float, sleep: Callable[[float], None] = time.sleep) -> None:
        self.model = model
        self.base_url = base_url
        self._key = api_key
        self.timeout_s = timeout_s
        self.retries = retries
        self.backoff_s = backoff_s
        self._sleep = sleep
        self.requests_sent = 0

    def _send(self, request: ModelRequest) -> ModelReply:  # pragma: no cover - provider's part
        raise NotImplementedError

    def _probe(self) -> None:  # pragma: no cover - provider's part
        raise NotImplementedError

    def _error(self, exc: BaseException) -> ModelError:
        """A provider's exception as a ModelError (never carrying the key)."""
        raise NotImplementedError  # pragma: no cover

    def complete(self, request: ModelRequest) -> ModelReply:
        t0 = time.perf_counter()
        attempt = 0
        while True:
            attempt += 1
            self.requests_sent += 1
            try:
                reply = self._send(request)
            except Exception as exc:  # the SDKs raise many kinds: each becomes a ModelError
                err = exc if isinstance(exc, ModelError) else self._error(exc)
                if retryable(err.status) and attempt <= self.retries:
                    self._sleep(self.backoff_s * 2 ** (attempt - 1))
                    continue
                raise ModelError(err.kind, redact(str(err), self._key), err.status,
                                 latency_s=time.perf_counter() - t0, attempts=attempt) from None
            reply.latency_s = time.perf_counter() - t0
            reply.attempts = attempt
            return reply

    def check(self) -> None:
        try:
            self._probe()
        except Exception as exc:
            err = exc if isinstance(exc, ModelError) else self._error(exc)
            where = self.base_url or f"the {self.provider} API"
            if err.status in (401, 403):
                raise OpalInputError(f"the model server at {where} refused the API key "
                                     f"(HTTP {err.status})") from None
            if err.kind in ("connection", "timeout"):
                raise OpalInputError(f"cannot reach the model server at {where} "
                                     f"({redact(str(err), self._key)})") from None
            # any other answer (404 on a server without a model list, ...) shows the server is there


def sdk_error_kind(exc: BaseException) -> str:
    """timeout or connection from an HTTP library's exception class names (httpx, httpx2, ...)."""
    names = [c.__name__ for c in type(exc).__mro__]
    if any("Timeout" in n for n in names):
        return "timeout"
    return "connection"
