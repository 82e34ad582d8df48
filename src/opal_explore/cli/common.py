"""What every command shares: the progress line on stderr, the --llm-* flags as settings, the
--start-xyz parser."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from opal_explore.config import LLM_ON_ERROR, LLM_PROVIDERS, LlmConfig
from opal_explore.errors import OpalInputError


def say(line: str) -> None:
    """One progress line on stderr, prefixed ``opal:``."""
    print(f"opal: {line}", file=sys.stderr, flush=True)


LLM_FLAGS = {  # flag -> setting of config.LlmConfig
    "llm_provider": "provider", "llm_model": "model", "llm_base_url": "base_url",
    "llm_api_key_env": "api_key_env", "llm_timeout_s": "timeout_s", "llm_retries": "retries",
    "llm_temperature": "temperature", "llm_cache": "cache_dir", "llm_on_error": "on_error",
}


def add_llm_args(p: argparse.ArgumentParser, bench: bool = False) -> None:
    """The language-model selectors' flags (opal-v/of/l@R); each sets one llm.* setting (the
    defaults in the help are config.LlmConfig's)."""
    d = LlmConfig()
    g = p.add_argument_group("language-model selectors (opal-v@R, opal-of@R, opal-l@R; extra [llm])")
    g.add_argument("--llm-provider", choices=list(LLM_PROVIDERS), default=None,
                   help=f"gemini (google-genai) or openai (any OpenAI-compatible server) (default: {d.provider})")
    g.add_argument("--llm-model", default=None, help=f"model name (default: {d.model})")
    g.add_argument("--llm-base-url", default=None,
                   help="the server, e.g. http://localhost:11434/v1 for Ollama (default: the provider's)")
    g.add_argument("--llm-api-key-env", default=None, metavar="VAR",
                   help="environment variable holding the API key (default: GEMINI_API_KEY / OPENAI_API_KEY; "
                   "none needed for a --llm-base-url server when not given)")
    g.add_argument("--llm-timeout-s", type=float, default=None,
                   help=f"one request's time limit (default: {d.timeout_s:g})")
    g.add_argument("--llm-retries", type=int, default=None, help=f"retries after HTTP 429/5xx (default: {d.retries})")
    g.add_argument("--llm-temperature", type=float, default=None,
                   help=f"sampling temperature (default: {d.temperature:g})")
    g.add_argument("--llm-cache", default=None, metavar="DIR",
                   help="answer cache: a rerun against it sends no request"
                   + (" (default: OUT/llm-cache, shared by every model method)" if bench else " (default: none)"))
    g.add_argument("--llm-on-error", choices=list(LLM_ON_ERROR), default=None,
                   help="an unusable answer falls back to the NFP choice (recorded), or fails the run "
                   f"(default: {d.on_error})")


def llm_sets(args: argparse.Namespace) -> list[str]:
    """The --llm-* flags given, as --set items (section llm)."""
    out = []
    for flag, key in LLM_FLAGS.items():
        value = getattr(args, flag, None)
        if value is None:
            continue
        if key == "cache_dir":
            value = str(Path(value).expanduser().resolve())  # workers may run elsewhere
        out.append(f"llm.{key}={value}")
    return out



def parse_xyz(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError as exc:
        raise OpalInputError(f"--start-xyz {text!r}: expected three numbers 'x,y,z'") from exc
    if len(vals) != 3:
        raise OpalInputError(f"--start-xyz {text!r}: expected three numbers 'x,y,z'")
    return vals

