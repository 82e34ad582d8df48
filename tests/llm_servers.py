"""Loopback model servers for the tests: OpenAI chat completions and the Gemini REST protocol.

Each answers from a script, one step per generation request (the last step repeats):

    "valid"      a JSON choice of the lowest valid id in the prompt (in a ```json fence)
    "valid-last" the same with the highest valid id
    "bad-id"     an id that is not in the list
    "malformed"  text that is no JSON
    "500", "503" (any number) that HTTP status (the client retries 408, 429 and 5xx)
    "slow"       a valid answer after ``slow_s`` seconds (past the client's timeout)

The servers know the models ``models`` (the OpenAI list, Gemini's models.get, generation: any
other model is a 404); with ``list_models=False`` they have no model list or lookup at all (HTTP 404), like some
local servers. A generation request whose prompt names no valid ids (the one-token probe of a
client's check) is answered "OK" and takes no step of the script.

Every request is recorded (path, headers, JSON body), so that tests can see what was sent.
"""

from __future__ import annotations

import json
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

MODELS = ("fake", "fake-model", "fake-vlm", "gemini-fake")  # the models the test servers serve
VALID_IDS = re.compile(r"Valid frontier IDs for this request are \[([0-9, ]*)\]")


def valid_ids(prompt: str) -> list[int]:
    m = VALID_IDS.search(prompt)
    assert m, "the prompt names no valid ids"
    return [int(v) for v in m.group(1).split(",") if v.strip()]


class ScriptedServer:
    protocol = "?"

    def __init__(self, script: list[str], slow_s: float = 2.0, models: tuple[str, ...] = MODELS,
                 list_models: bool = True) -> None:
        self.script = list(script)
        self.slow_s = slow_s
        self.models = tuple(models)
        self.list_models = list_models
        self.requests: list[dict[str, Any]] = []  # every request, probes included
        self.generations = 0
        self._lock = threading.Lock()
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # quiet
                pass

            def do_GET(self):
                owner._record(self, None)
                owner._probe(self)

            def do_POST(self):
                n = int(self.headers.get("Content-Length") or 0)
                body = json.loads(self.rfile.read(n) or b"{}")
                owner._record(self, body)
                owner._generate(self, body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.httpd.block_on_close = False
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()

    def _record(self, h: BaseHTTPRequestHandler, body) -> None:
        with self._lock:
            self.requests.append({"method": h.command, "path": h.path, "headers": {k.lower(): v for k, v in h.headers.items()}, "body": body})

    @property
    def generation_requests(self) -> list[dict[str, Any]]:
        """The generation requests of the selector's queries (probes not counted)."""
        return [r for r in self.requests if r["method"] == "POST" and not self._is_probe(r["body"])]

    @property
    def probe_requests(self) -> list[dict[str, Any]]:
        return [r for r in self.requests if r["method"] == "POST" and self._is_probe(r["body"])]

    def _is_probe(self, body) -> bool:
        return VALID_IDS.search(self.prompt_of(body)) is None

    def _step(self) -> str:
        with self._lock:
            i = self.generations
            self.generations += 1
        return self.script[min(i, len(self.script) - 1)]

    def _send(self, h: BaseHTTPRequestHandler, status: int, obj: Any) -> None:
        data = json.dumps(obj).encode()
        try:
            h.send_response(status)
            h.send_header("Content-Type", "application/json")
            h.send_header("Content-Length", str(len(data)))
            h.end_headers()
            h.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up (timeout)

    def answer_text(self, step: str, prompt: str) -> str:
        ids = valid_ids(prompt)
        if step == "malformed":
            return "I think frontier three looks best, {selected: maybe"
        chosen = {"valid": ids[0], "slow": ids[0], "valid-last": ids[-1], "bad-id": max(ids) + 1000}[step]
        obj = {"selected_frontier_id": chosen, "confidence": 0.8,
               "reasoning": "It is close and the frame shows an open doorway."}
        return "```json\n" + json.dumps(obj) + "\n```"

    def _generate(self, h, body) -> None:
        if self.model_of(h, body) not in self.models:
            self._send(h, 404, {"error": {"code": 404, "message": "model not found", "status": "NOT_FOUND"}})
            return
        if self._is_probe(body):
            self._send(h, 200, self.reply("OK"))
            return
        step = self._step()
        if step.isdigit():
            self._send(h, int(step), {"error": {"code": int(step), "message": "scripted", "status": "SCRIPTED"}})
            return
        if step == "slow":
            time.sleep(self.slow_s)
        self._send(h, 200, self.reply(self.answer_text(step, self.prompt_of(body))))

    # protocol-specific
    def prompt_of(self, body) -> str:
        raise NotImplementedError

    def model_of(self, h, body) -> str:
        raise NotImplementedError

    def reply(self, text: str) -> dict:
        raise NotImplementedError

    def _probe(self, h) -> None:
        raise NotImplementedError

    def images_of(self, body) -> list[bytes]:
        raise NotImplementedError


class OpenAIServer(ScriptedServer):
    """``POST {base}/chat/completions``, ``GET {base}/models``; base URL ``http://127.0.0.1:PORT/v1``."""

    protocol = "openai"

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def prompt_of(self, body) -> str:
        return "\n".join(c["text"] for m in body["messages"] for c in m["content"] if c["type"] == "text")

    def model_of(self, h, body) -> str:
        return body.get("model", "")

    def images_of(self, body) -> list[bytes]:
        import base64

        out = []
        for m in body["messages"]:
            for c in m["content"]:
                if c["type"] == "image_url":
                    url = c["image_url"]["url"]
                    assert url.startswith("data:image/png;base64,")
                    out.append(base64.b64decode(url.split(",", 1)[1]))
        return out

    def reply(self, text: str) -> dict:
        return {"id": "chatcmpl-1", "object": "chat.completion", "created": 0, "model": "fake",
                "choices": [{"index": 0, "finish_reason": "stop",
                             "message": {"role": "assistant", "content": text}}],
                "usage": {"prompt_tokens": 120, "completion_tokens": 30, "total_tokens": 150}}

    def _probe(self, h) -> None:
        if self.list_models and h.path.rstrip("/").endswith("/models"):
            self._send(h, 200, {"object": "list", "data": [{"id": m, "object": "model", "created": 0,
                                                            "owned_by": "test"} for m in self.models]})
        else:
            self._send(h, 404, {"error": {"message": "not found"}})


class GeminiServer(ScriptedServer):
    """``POST /v1beta/models/{model}:generateContent``, ``GET /v1beta/models/{model}``."""

    protocol = "gemini"

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def prompt_of(self, body) -> str:
        return "\n".join(p["text"] for c in body["contents"] for p in c["parts"] if "text" in p)

    def model_of(self, h, body) -> str:
        return h.path.split("/models/", 1)[1].split(":", 1)[0] if "/models/" in h.path else ""

    def images_of(self, body) -> list[bytes]:
        import base64

        out = []
        for c in body["contents"]:
            for p in c["parts"]:
                blob = p.get("inlineData") or p.get("inline_data")
                if blob:
                    assert (blob.get("mimeType") or blob.get("mime_type")) == "image/png"
                    data = blob["data"].replace("-", "+").replace("_", "/")  # the SDK sends URL-safe
                    out.append(base64.b64decode(data + "=" * (-len(data) % 4)))
        return out

    def reply(self, text: str) -> dict:
        return {"candidates": [{"content": {"role": "model", "parts": [{"text": text}]},
                                "finishReason": "STOP", "index": 0}],
                "usageMetadata": {"promptTokenCount": 200, "candidatesTokenCount": 40, "totalTokenCount": 240},
                "modelVersion": "fake"}

    def _probe(self, h) -> None:
        name = h.path.split("/models/", 1)[1].split("?")[0] if "/models/" in h.path else None
        if self.list_models and name in self.models:
            self._send(h, 200, {"name": f"models/{name}", "displayName": name,
                                "supportedGenerationMethods": ["generateContent"]})
        else:
            self._send(h, 404, {"error": {"code": 404, "message": "not found", "status": "NOT_FOUND"}})
