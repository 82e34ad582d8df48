"""OpenAI-compatible chat completions through the official ``openai`` package (extra ``[llm]``).

Works with OpenAI itself and with local servers speaking the same protocol (Ollama, vLLM,
llama.cpp's server) through ``base_url``. Images travel as base64 ``data:image/png`` URLs. The
SDK's own retries are off: :class:`~opal_explore.llm.base.HttpModelClient` retries.
"""

from __future__ import annotations

import base64

from opal_explore.errors import OpalInputError
from opal_explore.llm.base import (
    LLM_EXTRA_HINT,
    HttpModelClient,
    ModelError,
    ModelReply,
    ModelRequest,
    model_listed,
    sdk_error_kind,
)


def _import_openai():
    try:
        import openai
    except ImportError:
        raise OpalInputError(f"provider openai needs the openai package: {LLM_EXTRA_HINT}") from None
    return openai


def chat_messages(request: ModelRequest) -> list[dict]:
    """One user message whose content lists the text and image parts in order."""
    content: list[dict] = []
    for part in request.parts:
        if isinstance(part, bytes):
            url = "data:image/png;base64," + base64.b64encode(part).decode("ascii")
            content.append({"type": "image_url", "image_url": {"url": url}})
        else:
            content.append({"type": "text", "text": part})
    return [{"role": "user", "content": content}]


class OpenAIChatClient(HttpModelClient):
    provider = "openai"

    def __init__(self, model: str, base_url: str, api_key: str | None, timeout_s: float, retries: int,
                 backoff_s: float, **kw) -> None:
        super().__init__(model, base_url, api_key, timeout_s, retries, backoff_s, **kw)
        openai = _import_openai()
        self._openai = openai
        # a local server needs no key, but the SDK insists on one: a placeholder that is no secret
        self._client = openai.OpenAI(api_key=api_key or "no-key", base_url=base_url or None,
                                     timeout=timeout_s, max_retries=0)

    def _send(self, request: ModelRequest) -> ModelReply:
        resp = self._client.chat.completions.create(
            model=self.model, messages=chat_messages(request), temperature=request.temperature,
            max_tokens=request.max_output_tokens)
        if not resp.choices:
            raise ModelError("reply", "the server answered with no choices")
        text = resp.choices[0].message.content or ""
        usage = resp.usage
        return ModelReply(text=text,
                          prompt_tokens=getattr(usage, "prompt_tokens", None) if usage else None,
                          completion_tokens=getattr(usage, "completion_tokens", None) if usage else None)

    def _models(self) -> tuple[bool | None, list[str]]:
        ids = [str(m.id) for m in self._client.models.list()]
        if not ids:
            return None, []  # an empty list tells nothing (a server that lists no models)
        return model_listed(self.model, ids), ids

    def _error(self, exc: BaseException) -> ModelError:
        o = self._openai
        if isinstance(exc, o.APIStatusError):
            return ModelError("http", f"HTTP {exc.status_code} from the server", exc.status_code)
        if isinstance(exc, o.APITimeoutError):
            return ModelError("timeout", f"no answer within {self.timeout_s:g} s")
        if isinstance(exc, o.APIConnectionError):
            cause = exc.__cause__ or exc.__context__
            return ModelError("connection", f"connection failed ({type(cause or exc).__name__})")
        kind = sdk_error_kind(exc)
        if kind == "timeout":
            return ModelError("timeout", f"no answer within {self.timeout_s:g} s")
        return ModelError("reply", f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
