"""A scripted OpenAI-compatible chat server on a local port, for tests.

It speaks just enough of ``/v1/chat/completions`` for the official SDK: each request is recorded
(headers, JSON body, arrival time) and answered with the next scripted `Reply` (a fixed reply, or a
function of the request body). Replies can misbehave the ways real servers and proxies do: refuse, stop
at the token limit, be slow, fail with any status and headers (``retry-after``), send HTML or a body
that is not JSON, echo the request's ``Authorization`` header in an error, or close the connection
after the headers. `ScriptedChatServer.https_url` points an https client at this plain-HTTP server, so
its TLS handshake fails.

Example:
    >>> with ScriptedChatServer([Reply('{"skill": "done"}')]) as server:
    ...     VLMClient(VLMConfig(model="gpt-4.1", base_url=server.base_url))
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass(frozen=True)
class Reply:
    """One scripted answer.

    Attributes:
        content: the assistant message's content (None sends ``null``).
        status: the HTTP status; anything but 200 sends an OpenAI-style error body.
        raw_body: sent verbatim instead of a ChatCompletion or error body (malformed JSON, HTML, "").
        delay_s: wait this long before answering (to exceed a client's timeout).
        headers: extra response headers (e.g. ``retry-after``).
        finish_reason: the choice's finish reason (``stop``, ``length``, ``content_filter``).
        error: the error message for a non-200 status.
        refusal: the assistant message's ``refusal`` (OpenAI's structured-output refusal).
        completion_tokens: the usage to report; None counts the words of ``content``.
        content_type: the response's ``content-type``.
        echo_authorization: append the request's ``Authorization`` header to ``error`` (a proxy that
            quotes the request back).
        cut_body_at: send the headers (with the full ``content-length``), then only this many bytes of
            the body, then close the connection; None sends the whole body.
    """

    content: str | None = ""
    status: int = 200
    raw_body: str | None = None
    delay_s: float = 0.0
    headers: Mapping[str, str] = field(default_factory=dict)
    finish_reason: str = "stop"
    error: str = "scripted error"
    refusal: str | None = None
    completion_tokens: int | None = None
    content_type: str = "application/json"
    echo_authorization: bool = False
    cut_body_at: int | None = None


PROMPT_TOKENS = 100
"""The ``prompt_tokens`` every scripted completion reports."""

BAD_GATEWAY_HTML = (
    "<html>\r\n<head><title>502 Bad Gateway</title></head>\r\n<body>\r\n"
    "<center><h1>502 Bad Gateway</h1></center>\r\n<hr><center>nginx/1.25.3</center>\r\n"
    "</body>\r\n</html>\r\n"
)
"""What nginx sends when the model server behind it is down."""

Script = Reply | Callable[[dict[str, Any]], Reply]


@dataclass(frozen=True)
class RecordedRequest:
    """A request the server received.

    Attributes:
        path: the URL path (``/v1/chat/completions``).
        headers: the request headers (lower-case names).
        body: the decoded JSON body ({} when there was none).
        at_s: ``time.monotonic()`` when it arrived.
    """

    path: str
    headers: Mapping[str, str]
    body: dict[str, Any]
    at_s: float = 0.0


class ScriptedChatServer:
    """A local chat-completions server answering from a script, one reply per request.

    Args:
        script: replies in order; a callable is given the request body and returns the reply.
        default: the reply once the script is spent (None: HTTP 500 "script exhausted").
        host: interface to bind (loopback).
    """

    def __init__(self, script: Iterable[Script] = (), default: Reply | None = None, host: str = "127.0.0.1"):
        self._script: list[Script] = list(script)
        self._default = default
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self.requests: list[RecordedRequest] = []
        self._httpd = ThreadingHTTPServer((host, 0), self._handler_class())
        self._httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        """The ``base_url`` to give a client (``http://127.0.0.1:PORT/v1``)."""
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    @property
    def https_url(self) -> str:
        """An ``https://`` URL for this plain-HTTP server: a client's TLS handshake fails on it."""
        return self.base_url.replace("http://", "https://", 1)

    @property
    def chat_requests(self) -> list[RecordedRequest]:
        """The chat-completion requests received so far."""
        return [r for r in self.requests if r.path.endswith("/chat/completions")]

    def push(self, *replies: Script) -> None:
        """Append replies to the script."""
        with self._lock:
            self._script.extend(replies)

    def start(self) -> ScriptedChatServer:
        """Serve in a background thread."""
        self._thread = threading.Thread(
            target=self._httpd.serve_forever,
            kwargs={"poll_interval": 0.02},
            name="scripted-chat",
            daemon=True,
        )
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and release the port (slow replies in flight are cut short)."""
        self._closing.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self) -> ScriptedChatServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _next(self, body: dict[str, Any]) -> Reply:
        with self._lock:
            item = self._script.pop(0) if self._script else None
        if item is None:
            return self._default or Reply(status=500, error="scripted server: script exhausted")
        return item(body) if callable(item) else item

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, format: str, *args: Any) -> None:
                """Silence the default stderr access log."""

            def log_error(self, format: str, *args: Any) -> None:
                """Silence the garbage-request log (a TLS handshake sent to plain HTTP)."""

            def do_GET(self) -> None:
                models = {"object": "list", "data": [{"id": "scripted", "object": "model"}]}
                self._send(Reply(), json.dumps(models))

            def do_POST(self) -> None:
                length = int(self.headers.get("content-length") or 0)
                raw = self.rfile.read(length) if length else b""
                try:
                    body = json.loads(raw) if raw else {}
                except ValueError:
                    body = {}
                headers = {k.lower(): v for k, v in self.headers.items()}
                with server._lock:
                    server.requests.append(RecordedRequest(self.path, headers, body, time.monotonic()))
                reply = server._next(body)
                if reply.delay_s > 0 and server._closing.wait(reply.delay_s):
                    return
                if reply.raw_body is not None:
                    payload = reply.raw_body
                elif reply.status != 200:
                    message = reply.error
                    if reply.echo_authorization:
                        message += f" (request header Authorization: {headers.get('authorization', '')})"
                    error = {"message": message, "type": "scripted", "param": None, "code": None}
                    payload = json.dumps({"error": error})
                else:
                    payload = json.dumps(_completion(body.get("model", "scripted"), reply))
                self._send(reply, payload)

            def _send(self, reply: Reply, payload: str) -> None:
                data = payload.encode("utf-8")
                try:
                    self.send_response(reply.status)
                    self.send_header("content-type", reply.content_type)
                    self.send_header("content-length", str(len(data)))
                    for k, v in reply.headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    if reply.cut_body_at is None:
                        self.wfile.write(data)
                        return
                    self.wfile.write(data[: reply.cut_body_at])
                    self.wfile.flush()
                    self.close_connection = True
                    self.connection.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass  # the client gave up (timeout) before the answer came

        return Handler


def _completion(model: str, reply: Reply) -> dict[str, Any]:
    """A ChatCompletion body carrying a scripted reply."""
    completion_tokens = (
        len((reply.content or "").split()) if reply.completion_tokens is None else reply.completion_tokens
    )
    return {
        "id": f"chatcmpl-scripted-{time.monotonic_ns()}",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": reply.content, "refusal": reply.refusal},
                "finish_reason": reply.finish_reason,
                "logprobs": None,
            }
        ],
        "usage": {
            "prompt_tokens": PROMPT_TOKENS,
            "completion_tokens": completion_tokens,
            "total_tokens": PROMPT_TOKENS + completion_tokens,
        },
    }
