"""Frames from an IP camera over HTTP or HTTPS, read on their own thread (no Drake, no OpenCV video backend).

``StreamSource(url, timeout_s=2.0, assumed_latency_s=0.066)`` is a ``FrameSource``: ``read()`` returns
``(t, frame_bgr, None)`` for the newest frame not yet handed out (frames that arrive while the caller is busy are
dropped, not queued, so a slow pipeline never falls behind the camera), or raises a one-line ``IdseError`` saying
why the stream ended. Two kinds of URL:

- an MJPEG stream: ``multipart/x-mixed-replace`` (the form mjpg-streamer, most IP cameras and the emulated camera
  serve), each part a JPEG with its own headers; parts with or without ``Content-Length`` (without it a part
  ends at the JPEG's end marker followed by a line break, or else at the next boundary line);
- a JPEG snapshot (``Content-Type: image/...``): fetched again at ``poll_hz``.

Time stamps (``t``, seconds on ``time.monotonic()``'s clock, the clock of the hardware loop's cycle starts): the
frame's exposure from its ``X-Timestamp`` header when the server sends one (mjpg-streamer's form: seconds with a
fraction). A stamp within 10 s before its arrival on the wall clock, in seconds, milliseconds or microseconds, is
Unix time (converted to the monotonic clock); one within 10 s on the monotonic clock is that clock (a camera on this
machine); anything else is a camera's own clock, its unit read from the spacing of the first two frames, mapped by
the smallest arrival-minus-stamp seen so far (so its frames are placed late by the camera's own delay plus the
fastest transfer seen, which a foreign clock cannot reveal; the first frame is placed as an unstamped one). A
frame is never placed after its arrival. Without a header (many IP cameras), ASSUMED: the frame was exposed
``assumed_latency_s`` before its last byte arrived (the scenario's ``instrumentation.camera.latency_s``);
``stamps`` says which rule was used.

Failures are one line naming the URL: no answer (refused, unknown host, nothing within ``timeout_s``), an HTTP
error status, a body that is neither MJPEG nor an image, a stream that ends, stalls for ``timeout_s`` or sends
undecodable frames. Credentials in the URL (``http://user:pass@host/...``) are sent as HTTP basic
authentication; an HTTPS camera's certificate must verify.
"""

import base64
import http.client
import math
import socket
import ssl
import threading
import time
from urllib.parse import unquote, urlsplit

import cv2
import numpy as np

from hardware_interface.vision.sources import FrameSource
from models.errors import IdseError

MAX_LINE = 8192
MAX_PART_BYTES = 32 * 1024 * 1024
"""A part larger than this is not a camera frame."""
READER_FIRST_S = 0.25
"""s the caller waits beyond ``timeout_s`` before its own "no frame" verdict, so that when the stream went silent the
reader thread's timeout, which names that cause ("stalled"), is reported (a loaded machine may run that thread late)."""
BAD_FRAMES_IN_A_ROW = 10
"""Consecutive undecodable parts that end the stream."""
STAMP_WINDOW_S = 10.0


def is_url(spec: str) -> bool:
    return spec.startswith(("http://", "https://"))


class _Target:
    """A URL split for ``http.client``: scheme, host, port, path with query, and the basic-auth header."""

    def __init__(self, url: str) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise IdseError(f"{url}: expected an http:// or https:// URL with a host")
        try:
            port = parts.port
        except ValueError:
            raise IdseError(f"{url}: the port is not a number in 0..65535") from None
        self.url, self.https, self.host = url, parts.scheme == "https", parts.hostname
        self.port = port or (443 if self.https else 80)
        self.path = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
        self.headers = {"User-Agent": "idse", "Accept": "multipart/x-mixed-replace, image/jpeg, */*"}
        if parts.username is not None:
            token = f"{unquote(parts.username)}:{unquote(parts.password or '')}".encode()
            self.headers["Authorization"] = "Basic " + base64.b64encode(token).decode()
        # The URL as it may be shown (no password).
        self.shown = url if parts.password is None else url.replace(f":{parts.password}@", ":***@", 1)

    def connect(self, timeout_s: float) -> tuple[http.client.HTTPConnection, http.client.HTTPResponse]:
        """Send the GET and read the response's head; IdseError with the reason if there is no usable answer."""
        if self.https:
            conn = http.client.HTTPSConnection(self.host, self.port, timeout=timeout_s,
                                               context=ssl.create_default_context())
        else:
            conn = http.client.HTTPConnection(self.host, self.port, timeout=timeout_s)
        try:
            conn.request("GET", self.path, headers=self.headers)
            response = conn.getresponse()
        except TimeoutError:
            conn.close()
            raise IdseError(f"{self.shown}: no answer within {timeout_s:g} s") from None
        except ConnectionRefusedError:
            conn.close()
            raise IdseError(f"{self.shown}: connection refused (nothing listens on port {self.port})") from None
        except socket.gaierror:
            conn.close()
            raise IdseError(f"{self.shown}: unknown host '{self.host}'") from None
        except ssl.SSLError as e:
            conn.close()
            raise IdseError(f"{self.shown}: TLS failed ({e.reason or e})") from None
        except (OSError, http.client.HTTPException) as e:
            conn.close()
            raise IdseError(f"{self.shown}: no usable answer ({type(e).__name__}: {e})") from None
        if response.status != 200:
            conn.close()
            raise IdseError(f"{self.shown}: the camera answered HTTP {response.status} {response.reason}")
        return conn, response


def _content_type(response) -> tuple[str, dict[str, str]]:
    """The media type (lower case) and its parameters."""
    raw = response.getheader("Content-Type", "") or ""
    kind, *params = [p.strip() for p in raw.split(";")]
    values = {}
    for p in params:
        key, _, value = p.partition("=")
        values[key.strip().lower()] = value.strip().strip('"')
    return kind.lower(), values


def stamp_value(raw: str | None) -> float | None:
    """An ``X-Timestamp`` header's number, or None if absent or not a finite number."""
    if raw is None:
        return None
    try:
        x = float(raw.strip())
    except ValueError:
        return None
    return x if math.isfinite(x) else None


UNITS = (1.0, 1e-3, 1e-6)
"""Seconds per stamp unit tried: seconds, milliseconds, microseconds."""


class StampClock:
    """Server stamps to ``time.monotonic()`` seconds (see the module docstring); ``kind`` names the rule in use:
    ``wall``, ``monotonic``, ``camera`` (own clock, minimum-delay mapping) or ``arrival`` (no stamp)."""

    def __init__(self, assumed_latency_s: float) -> None:
        self.assumed_latency_s = assumed_latency_s
        self.kind: str | None = None
        self.unit_s = 1.0
        self._offset = math.inf
        self._first: tuple[float, float] | None = None

    def place(self, stamp: float | None, arrival: float) -> float:
        """The exposure time of a frame whose last byte arrived at ``arrival`` (monotonic s); ``stamp`` is the
        header's number (``stamp_value``) or None."""
        if stamp is None:
            if self.kind is None:
                self.kind = "arrival"
            return arrival - self.assumed_latency_s
        wall_minus_mono = time.time() - time.monotonic()
        if self.kind in (None, "arrival"):
            for kind, now in (("wall", arrival + wall_minus_mono), ("monotonic", arrival)):
                unit = next((u for u in UNITS if 0.0 <= now - stamp * u < STAMP_WINDOW_S), None)
                if unit is not None:
                    self.kind, self.unit_s = kind, unit
                    break
            else:
                self.kind = "camera"
        if self.kind == "wall":
            t = stamp * self.unit_s - wall_minus_mono
        elif self.kind == "monotonic":
            t = stamp * self.unit_s
        else:
            if self._first is None:  # the unit shows in the spacing of two frames
                self._first = (stamp, arrival)
                return arrival - self.assumed_latency_s
            if not math.isfinite(self._offset):
                ratio = (stamp - self._first[0]) / max(arrival - self._first[1], 1e-6)
                self.unit_s = min(UNITS, key=lambda u: abs(math.log10(max(ratio * u, 1e-12))))
            self._offset = min(self._offset, arrival - stamp * self.unit_s)
            t = stamp * self.unit_s + self._offset
        return min(t, arrival)


class StreamSource(FrameSource):
    """An IP camera's MJPEG stream or snapshot URL (see the module docstring). Connects in the constructor (a
    camera that does not answer fails there), then reads on a daemon thread until ``close()``."""

    live = True
    """Frames come in real time, stamped on ``time.monotonic()``'s clock."""

    def __init__(self, url: str, timeout_s: float = 2.0, assumed_latency_s: float = 0.066,
                 poll_hz: float = 30.0) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise IdseError(f"camera timeout: must be a positive number of seconds, got {timeout_s}")
        self.target = _Target(url)
        self.url = self.target.shown
        self.timeout_s, self.poll_period_s = float(timeout_s), 1.0 / poll_hz
        self.clock = StampClock(assumed_latency_s)
        self.error: str | None = None
        self.frames_received = 0
        self.frames_read = 0
        self.bad_frames = 0
        """Undecodable parts in a row (``BAD_FRAMES_IN_A_ROW`` of them end the stream)."""
        self.frames_undecodable = 0
        self._cond = threading.Condition()
        self._newest: tuple[int, bytes, float] | None = None
        self._handed = -1
        self._stop = threading.Event()
        self._conn, response = self.target.connect(self.timeout_s)
        kind, params = _content_type(response)
        if kind.startswith("multipart/") and params.get("boundary"):
            self.mode, boundary = "mjpeg", params["boundary"]
            run = lambda: self._read_stream(response, boundary.encode("latin-1"))  # noqa: E731
        elif kind.startswith("image/"):
            self.mode = "snapshot"
            run = lambda: self._poll(response)  # noqa: E731
        else:
            self._conn.close()
            raise IdseError(f"{self.url}: not a camera stream (Content-Type '{kind or 'none'}'; expected "
                            "multipart/x-mixed-replace MJPEG or image/jpeg)")
        self._thread = threading.Thread(target=self._guarded, args=(run,), name="camera-stream", daemon=True)
        self._thread.start()

    @property
    def stamps(self) -> str | None:
        """How frame times are obtained: ``wall``, ``monotonic``, ``camera`` (server stamps) or ``arrival``."""
        return self.clock.kind

    # --- the reader thread ----------------------------------------------------------------------------------

    def _guarded(self, run) -> None:
        try:
            run()
        except IdseError as e:
            self._fail(str(e))
        except TimeoutError:
            self._fail(f"{self.url}: the stream stalled (no data for {self.timeout_s:g} s) after "
                       f"{self.frames_received} frame(s)")
        except (OSError, http.client.HTTPException, ValueError) as e:
            self._fail(f"{self.url}: the stream broke after {self.frames_received} frame(s) ({type(e).__name__}: "
                       f"{e})")

    def _fail(self, why: str) -> None:
        if self._stop.is_set():
            return  # closed by us: not a failure
        with self._cond:
            self.error = why
            self._cond.notify_all()

    def _deliver(self, body: bytes, stamp: float | None, arrival: float) -> None:
        t = self.clock.place(stamp, arrival)
        with self._cond:
            self.frames_received += 1
            self._newest = (self.frames_received, body, t)
            self._cond.notify_all()

    def _ended(self) -> IdseError:
        return IdseError(f"{self.url}: the camera closed the stream after {self.frames_received} frame(s)")

    def _read_stream(self, response, boundary: bytes) -> None:
        marks = {b"--" + boundary, boundary}
        pending_head = False  # the boundary line of the next part was read already (a part without a length)
        while not self._stop.is_set():
            if not pending_head:
                line = response.readline(MAX_LINE)
                if not line:
                    raise self._ended()
                text = line.strip()
                if text in {m + b"--" for m in marks}:
                    raise self._ended()
                if text not in marks:
                    continue  # the blank line after a part, or a preamble
            pending_head = False
            headers = {}
            while True:
                line = response.readline(MAX_LINE)
                if not line:
                    raise self._ended()
                if not line.strip():
                    break
                key, _, value = line.decode("latin-1").partition(":")
                headers[key.strip().lower()] = value.strip()
            length = headers.get("content-length")
            if length is not None and length.isdigit() and int(length) <= MAX_PART_BYTES:
                body = response.read(int(length))
                if len(body) < int(length):
                    raise self._ended()
            else:
                chunks, size = [], 0
                while True:
                    line = response.readline(MAX_LINE)
                    if not line:
                        raise self._ended()
                    if line.strip() in marks:
                        pending_head = True
                        break
                    chunks.append(line)
                    size += len(line)
                    if size > MAX_PART_BYTES:
                        raise IdseError(f"{self.url}: a part of over {MAX_PART_BYTES >> 20} MB: not a camera frame")
                    if line.endswith((b"\xff\xd9\r\n", b"\xff\xd9\n")):
                        break  # the JPEG's end marker: the frame is complete now, not when the next part comes
                body = b"".join(chunks)
                body = body[:-2] if body.endswith(b"\r\n") else body[:-1] if body.endswith(b"\n") else body
            self._deliver(body, stamp_value(headers.get("x-timestamp")), time.monotonic())

    def _poll(self, response) -> None:
        while not self._stop.is_set():
            started = time.monotonic()
            body = response.read()
            self._deliver(body, stamp_value(response.getheader("X-Timestamp")), time.monotonic())
            self._conn.close()
            self._stop.wait(max(self.poll_period_s - (time.monotonic() - started), 0.0))
            if self._stop.is_set():
                return
            self._conn, response = self.target.connect(self.timeout_s)

    # --- the caller's side ----------------------------------------------------------------------------------

    def read(self):
        """The newest frame not yet handed out: (t, frame_bgr, None); IdseError when the stream has ended."""
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self.error is not None or self._stop.is_set() or (
                    self._newest is not None and self._newest[0] > self._handed),
                    timeout=self.timeout_s + READER_FIRST_S)
                if self._newest is not None and self._newest[0] > self._handed:
                    seq, body, t = self._newest
                    self._handed = seq
                elif self._stop.is_set():
                    return None
                elif self.error is not None:
                    raise IdseError(self.error)
                else:
                    raise IdseError(f"{self.url}: no frame for {self.timeout_s:g} s after "
                                    f"{self.frames_received} frame(s)")
            frame = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
            if frame is not None and frame.ndim == 3 and frame.shape[2] == 3:
                self.frames_read += 1
                self.bad_frames = 0
                return t, frame, None
            self.bad_frames += 1
            self.frames_undecodable += 1
            if self.bad_frames >= BAD_FRAMES_IN_A_ROW:
                raise IdseError(f"{self.url}: {self.bad_frames} frames in a row are not decodable images (JPEG)")

    @property
    def frames_dropped(self) -> int:
        """Frames that arrived while the caller was busy and were replaced by newer ones."""
        return self.frames_received - self.frames_read - self.frames_undecodable

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        sock = getattr(self._conn, "sock", None)
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)  # wakes the reader's blocking recv
            except OSError:
                pass
        self._conn.close()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=self.timeout_s + 1.0)


def fetch(url: str, timeout_s: float = 5.0, limit_bytes: int = 1 << 20) -> bytes:
    """The body of a GET of ``url`` (at most ``limit_bytes``), or a one-line IdseError."""
    target = _Target(url)
    conn, response = target.connect(timeout_s)
    try:
        body = response.read(limit_bytes + 1)
    except (OSError, http.client.HTTPException) as e:
        raise IdseError(f"{target.shown}: reading the answer failed ({type(e).__name__}: {e})") from None
    finally:
        conn.close()
    if len(body) > limit_bytes:
        raise IdseError(f"{target.shown}: the answer is larger than {limit_bytes >> 10} kB")
    return body
