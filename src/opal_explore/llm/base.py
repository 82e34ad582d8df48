"""The one small interface every model client implements, and what both providers share.

A request is an ordered list of parts (text, PNG images); a reply is the model's text with its
token counts and latency. :class:`HttpModelClient` holds the retry loop (HTTP 408, 429 and 5xx,
with exponential backoff), the check before a mission (the model is looked up) and the key
redaction; a provider implements ``_send``, ``_models`` and ``_error``.
No SDK is imported here: the decision layer may import this module.
"""

from __future__ import annotations

import difflib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from opal_explore.config import LlmConfig
from opal_explore.errors import OpalInputError

LLM_EXTRA_HINT = "pip install 'opal-explore[llm]'"


@dataclass(frozen=True)
class ModelRequest:
    """What the selector sends: text and PNG images (bytes), in the order the model reads them."""

    parts: tuple[str | bytes, ...]
    temperature: float = LlmConfig.temperature
    max_output_tokens: int = LlmConfig.max_output_tokens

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

    def check(self, say: Callable[[str], None] | None = None) -> None:
        """Before a mission: OpalInputError when the server cannot be reached, refuses the key or
        has not the model (``say`` gets a note when the server cannot list its models)."""
        ...


REDACT_MIN_CHARS = 4  # shorter "keys" are not redacted (they would blank ordinary text); not tuning
LISTED_MODELS_MAX = 8  # an unknown model's error lists the server's models when it has at most this many ...
CLOSE_MODELS, CLOSE_CUTOFF = 3, 0.6  # ... else the closest names (difflib's defaults): wording, not tuning


def redact(text: str, secret: str | None) -> str:
    """``text`` with every occurrence of the key replaced (error messages may echo requests)."""
    if secret and len(secret) >= REDACT_MIN_CHARS:
        return text.replace(secret, "***")
    return text


TRANSIENT_4XX = (408, 429)  # client-side statuses that say "later", not "never"
NO_MODEL_LIST = (404, 405, 501)  # a model list (or lookup) the server does not have


def retryable(status: int | None) -> bool:
    return status is not None and (status in TRANSIENT_4XX or 500 <= status < 600)


def transient(err: ModelError) -> bool:
    """A failure that a later attempt may not have: a timeout, no connection, HTTP 408, 429 or
    5xx. Everything else (a reply, unusable or not; another HTTP 4xx) is the server's answer."""
    return err.kind in ("timeout", "connection", "offline") or retryable(err.status)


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

    def _models(self) -> tuple[bool | None, list[str]]:  # pragma: no cover - provider's part
        """Whether the server has ``self.model`` (None: it cannot tell), with the ids it lists."""
        raise NotImplementedError

    def _with_retries(self, call: Callable[[], Any]) -> Any:
        """``call()`` retried like a query (HTTP 408, 429 and 5xx); its failure as a ModelError."""
        attempt = 0
        while True:
            attempt += 1
            self.requests_sent += 1
            try:
                return call()
            except Exception as exc:
                err = exc if isinstance(exc, ModelError) else self._error(exc)
                if retryable(err.status) and attempt <= self.retries:
                    self._sleep(self.backoff_s * 2 ** (attempt - 1))
                    continue
                err.attempts = attempt
                raise err from None

    def check(self, say: Callable[[str], None] | None = None) -> None:
        """Before a mission: the server answers, accepts the key and has the model.

        The model is looked up (OpenAI-compatible: the ``/models`` list; Gemini: ``models.get``).
        A server that cannot tell (no model list: HTTP 404, 405 or 501, or an empty list) gets one
        tiny generation request instead (one output token): the run goes on, with a note, only
        when it is answered. Any problem is an OpalInputError of one line."""
        where = self.base_url or f"the {self.provider} API"
        try:
            found, ids = self._with_retries(self._models)
        except ModelError as err:
            if not (err.kind == "reply" or err.status in NO_MODEL_LIST):
                raise self._check_error(err, where, "the model lookup") from None
            found, ids = None, []  # no model list here (or not one the SDK can read)
        if found is None:
            probe = ModelRequest(("Reply with the single word OK.",), max_output_tokens=1)
            try:
                self._with_retries(lambda: self._send(probe))
            except ModelError as err:
                if err.status == 404:  # the generation endpoint does not know the model either
                    raise OpalInputError(f"the model server at {where} has no model {self.model!r} (a "
                                         "lookup and a one-token probe answered HTTP 404): check --llm-model"
                                         ) from None
                if err.kind != "reply":  # a reply the SDK cannot use is still the model's answer
                    raise self._check_error(err, where, f"a probe of model {self.model!r}") from None
            if say:
                say(f"the model server at {where} lists no models; a one-token probe of "
                    f"{self.model!r} was answered, going on")
            return
        if not found:
            listed = ""
            if 0 < len(ids) <= LISTED_MODELS_MAX:
                listed = f" (it lists {', '.join(sorted(ids))})"
            elif ids:
                close = difflib.get_close_matches(self.model, ids, n=CLOSE_MODELS, cutoff=CLOSE_CUTOFF)
                listed = f" (it lists {len(ids)} models" + (f"; the closest: {', '.join(close)})" if close else ")")
            raise OpalInputError(f"the model server at {where} has no model {self.model!r}{listed}: "
                                 "check --llm-model")

    def _check_error(self, err: ModelError, where: str, what: str) -> OpalInputError:
        if err.status in (401, 403):
            return OpalInputError(f"the model server at {where} refused the API key (HTTP {err.status})")
        if err.kind in ("connection", "timeout"):
            return OpalInputError(f"cannot reach the model server at {where} ({redact(str(err), self._key)})")
        if err.status is not None and 400 <= err.status < 500 and err.status not in TRANSIENT_4XX:
            return OpalInputError(f"the model server at {where} refused {what} (HTTP {err.status}): "
                                  "check --llm-model")
        return OpalInputError(f"the model server at {where} failed {what} "
                              f"({redact(str(err), self._key)}, {err.attempts} attempts): try again later")


def model_listed(model: str, ids: list[str]) -> bool:
    """``model`` is among the listed ``ids`` (Gemini's ``models/`` prefix and Ollama's default
    ``:latest`` tag aside)."""
    def norm(name: str) -> str:
        name = name.strip()
        name = name[len("models/"):] if name.startswith("models/") else name
        return name[: -len(":latest")] if name.endswith(":latest") else name

    return norm(model) in {norm(i) for i in ids}


def sdk_error_kind(exc: BaseException) -> str:
    """timeout or connection from an HTTP library's exception class names (httpx, httpx2, ...)."""
    names = [c.__name__ for c in type(exc).__mro__]
    if any("Timeout" in n for n in names):
        return "timeout"
    return "connection"
