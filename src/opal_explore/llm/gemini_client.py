"""Gemini through Google's ``google-genai`` SDK (extra ``[llm]``), the paper's provider.

``base_url`` goes to the SDK's ``HttpOptions(base_url=...)`` (a proxy, or the test suite's
loopback server); the timeout is the SDK's, in milliseconds. The SDK's own retries are off:
:class:`~opal_explore.llm.base.HttpModelClient` retries.
"""

from __future__ import annotations

from opal_explore.errors import OpalInputError
from opal_explore.llm.base import (
    LLM_EXTRA_HINT,
    HttpModelClient,
    ModelError,
    ModelReply,
    ModelRequest,
    sdk_error_kind,
)


def _import_genai():
    try:
        from google import genai
        from google.genai import errors, types
    except ImportError:
        raise OpalInputError(f"provider gemini needs the google-genai package: {LLM_EXTRA_HINT}") from None
    return genai, types, errors


class GeminiClient(HttpModelClient):
    provider = "gemini"

    def __init__(self, model: str, base_url: str, api_key: str | None, timeout_s: float, retries: int,
                 backoff_s: float, **kw) -> None:
        super().__init__(model, base_url, api_key, timeout_s, retries, backoff_s, **kw)
        genai, types, errors = _import_genai()
        self._types, self._errors = types, errors
        opts = types.HttpOptions(base_url=base_url or None, timeout=max(1, int(round(timeout_s * 1000))),
                                 retry_options=types.HttpRetryOptions(attempts=1))
        self._client = genai.Client(vertexai=False, api_key=api_key or "no-key", http_options=opts)

    def _send(self, request: ModelRequest) -> ModelReply:
        t = self._types
        parts = [t.Part.from_bytes(data=p, mime_type="image/png") if isinstance(p, bytes)
                 else t.Part.from_text(text=p) for p in request.parts]
        resp = self._client.models.generate_content(
            model=self.model, contents=[t.Content(role="user", parts=parts)],
            config=t.GenerateContentConfig(temperature=request.temperature,
                                           max_output_tokens=request.max_output_tokens))
        text = "".join(p.text or "" for c in (resp.candidates or [])[:1] if c.content
                       for p in (c.content.parts or []))
        if not (resp.candidates or []):
            raise ModelError("reply", "the server answered with no candidates")
        u = resp.usage_metadata
        return ModelReply(text=text,
                          prompt_tokens=u.prompt_token_count if u else None,
                          completion_tokens=u.candidates_token_count if u else None)

    def _models(self) -> tuple[bool | None, list[str]]:
        # a 404 (no such model, or a proxy without models.get) leads to the one-token probe,
        # which a model the server does not have fails too
        self._client.models.get(model=self.model)
        return True, [self.model]

    def _error(self, exc: BaseException) -> ModelError:
        if isinstance(exc, self._errors.APIError):
            return ModelError("http", f"HTTP {exc.code} from the server", int(exc.code) if exc.code else None)
        kind = sdk_error_kind(exc)
        if kind == "timeout":
            return ModelError("timeout", f"no answer within {self.timeout_s:g} s")
        names = [c.__name__ for c in type(exc).__mro__]
        if any("Connect" in n or "Network" in n or "Transport" in n for n in names) or isinstance(exc, OSError):
            return ModelError("connection", f"connection failed ({type(exc).__name__})")
        return ModelError("reply", f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
