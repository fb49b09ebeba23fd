"""uvicorn's httptools protocol with a bound on a request's header section.

uvicorn calls back into Python for every header, before anything of the app runs: a review's
request with a million small headers (or one Cookie of 8 MiB, split later by the login check)
held the event loop 0.7-0.9 s, and with two such clients an e-stop waited 2.7 s. Past
:data:`MAX_HEADERS` headers or :data:`MAX_HEADER_BYTES` of them, the request is refused as
malformed (400, the connection closed) at once. A browser sends some 15-25 headers and a few
KiB (a session cookie of 43 characters).
"""

from __future__ import annotations

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

MAX_HEADERS = 100
MAX_HEADER_BYTES = 64 * 1024


class HeaderSectionTooLargeError(ValueError):
    pass


class BoundedHttpToolsProtocol(HttpToolsProtocol):
    def on_message_begin(self) -> None:
        self._header_count, self._header_bytes = 0, 0
        super().on_message_begin()

    def on_header(self, name: bytes, value: bytes) -> None:
        self._header_count += 1
        self._header_bytes += len(name) + len(value)
        if self._header_count > MAX_HEADERS or self._header_bytes > MAX_HEADER_BYTES:
            # raised inside httptools' callback: it comes out of feed_data as an
            # HttpParserCallbackError, which uvicorn answers 400 and closes
            raise HeaderSectionTooLargeError(
                f"more than {MAX_HEADERS} headers or {MAX_HEADER_BYTES} bytes of them"
            )
        super().on_header(name, value)
