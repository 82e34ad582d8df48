"""Model clients for the language-model selectors (OPAL-V, OPAL-OF, OPAL-L), behind one interface.

    client = open_client(cfg.llm)          # checked before the mission: key, server, extra
    reply = client.complete(ModelRequest(parts=("text", png_bytes, ...)))

``base.py`` (the interface, retries, redaction), ``openai_client.py`` (OpenAI-compatible chat
completions: OpenAI, Ollama, vLLM, llama.cpp), ``gemini_client.py`` (google-genai), ``cache.py``
(answers on disk). The SDKs are the optional extra ``[llm]``. The API key is read from the
environment variable the settings name, and is never written anywhere.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from opal_explore.config import LlmConfig
from opal_explore.errors import OpalInputError
from opal_explore.llm.base import ModelClient, ModelError, ModelReply, ModelRequest
from opal_explore.llm.cache import CachedClient, cache_has_entries

__all__ = ["ModelClient", "ModelError", "ModelReply", "ModelRequest", "CachedClient", "open_client",
           "key_variable"]

DEFAULT_KEY_VARS = {"gemini": "GEMINI_API_KEY", "openai": "OPENAI_API_KEY"}


def key_variable(llm: LlmConfig) -> str:
    return llm.api_key_env or DEFAULT_KEY_VARS[llm.provider]


def _api_key(llm: LlmConfig) -> tuple[str | None, str | None]:
    """The key, or None with the reason it is missing (None too when none is needed: a server
    of one's own at ``base_url`` with no key variable named)."""
    var = key_variable(llm)
    key = os.environ.get(var, "").strip()
    if key:
        return key, None
    if llm.base_url and not llm.api_key_env:
        return None, None  # Ollama, vLLM, llama.cpp: no key
    return None, (f"no API key for provider {llm.provider}: the environment variable {var} is not set "
                  "(--llm-api-key-env names another)")


def make_provider_client(llm: LlmConfig, api_key: str | None) -> ModelClient:
    kw = dict(model=llm.model, base_url=llm.base_url, api_key=api_key, timeout_s=llm.timeout_s,
              retries=llm.retries, backoff_s=llm.backoff_s)
    if llm.provider == "openai":
        from opal_explore.llm.openai_client import OpenAIChatClient

        return OpenAIChatClient(**kw)
    from opal_explore.llm.gemini_client import GeminiClient

    return GeminiClient(**kw)


def open_client(llm: LlmConfig, say: Callable[[str], None] | None = None, check: bool = True) -> ModelClient:
    """The client the settings describe, wrapped in the answer cache when ``cache_dir`` is set.

    Checked at once (``check``): the SDK is installed, the key variable is set, the server answers
    and has the model (these last two not when the cache already holds answers of this model: a
    replay sends no request at all). A missing key, an unreachable server or a model the server
    does not have is an OpalInputError, unless the cache already holds answers of the model: then
    the run replays from the cache alone (``say`` tells so) and a question the cache cannot
    answer falls back like any failed query."""
    replay = bool(llm.cache_dir) and cache_has_entries(llm.cache_dir, llm.model)
    key, missing = _api_key(llm)
    inner: ModelClient | None = None
    if missing is not None:
        if not replay:
            raise OpalInputError(missing)
        if say:
            say(f"{missing}; answering from the cache {llm.cache_dir} only")
    else:
        inner = make_provider_client(llm, key)
        if check and not replay:  # a replay sends nothing until the cache misses
            inner.check(say)
    if not llm.cache_dir:
        assert inner is not None
        return inner
    return CachedClient(inner, llm.cache_dir, model=llm.model, provider=llm.provider, base_url=llm.base_url)
