"""Where a rerun recording goes, and the runtime behind it: file, viewers, web server.

:class:`SinkSpec` says which sinks a recording goes to (a file, a native viewer,
a running viewer, the web viewer); :func:`open_sink` opens a recording stream on
them and :class:`WebServer` runs ``rerun --serve-web`` bound to 127.0.0.1 (never
to every interface).  The command line builds a :class:`SinkSpec` from its
options (:mod:`piezoviz.options.sinks`); Python callers build one directly.

Nothing here imports rerun until a sink is opened.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from piezoviz.errors import PiezovizError, UsageError
from piezoviz.ports import LOOPBACK, free_port, wait_for_port

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

DEFAULT_CONNECT: Final = "rerun+http://127.0.0.1:9876/proxy"
#: How long the ``rerun`` CLI may take to open its gRPC port (s).
SERVE_START_TIMEOUT: Final = 20.0
#: How long a viewer given by --rerun-connect may take to accept a connection (s).
VIEWER_PROBE_TIMEOUT: Final = 1.0
#: rerun's gRPC port when a URL gives none.
RERUN_GRPC_PORT: Final = 9876
#: The native viewer's memory limits: its own store, and what its server buffers for late
#: viewers (rerun's spawn's defaults).
VIEWER_MEMORY_LIMIT: Final = "75%"
VIEWER_SERVER_MEMORY_LIMIT: Final = "1GiB"


@dataclass(frozen=True, slots=True)
class SinkSpec:
    """Where a recording goes; empty (``not spec``) when no sink was asked for."""

    save: Path | None = None
    spawn: bool = False
    connect: str | None = None
    serve_web: bool = False
    web_port: int = 0  # 0: a free port
    grpc_port: int = 0

    def __bool__(self) -> bool:
        return bool(self.save or self.spawn or self.connect or self.serve_web)

    @property
    def viewer(self) -> bool:
        """A viewer watches live (spawned, connected or served), not only a file."""
        return bool(self.spawn or self.connect or self.serve_web)

    def describe(self) -> str:
        parts = []
        if self.save:
            parts.append(f"file {self.save}")
        if self.spawn:
            parts.append("a native viewer")
        if self.connect:
            parts.append(f"the viewer at {self.connect}")
        if self.serve_web:
            parts.append("the web viewer")
        return ", ".join(parts) or "nowhere"


def has_display() -> bool:
    """Whether a native window can open here (an X11 or Wayland display on Linux)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def check_display() -> None:
    """Refuse ``--spawn`` on a machine without a display, saying what to do instead."""
    if not has_display():
        raise UsageError(
            "piezoviz: --spawn needs a display and this machine has none ($DISPLAY and "
            "$WAYLAND_DISPLAY are unset): use --save FILE.rrd (then `rerun FILE.rrd` "
            "where there is a screen) or --serve-web (then open the printed URL in a browser)"
        )


def rerun_cli() -> str:
    """The ``rerun`` viewer binary (not its Python launcher, which would outlive a kill).

    The binary that ``rerun-sdk`` ships in ``rerun_cli``; else ``rerun`` beside
    this Python or on PATH.
    """
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        binary = Path(spec.origin).with_name("rerun.exe" if os.name == "nt" else "rerun")
        if binary.is_file():
            return str(binary)
    beside = Path(sys.executable).with_name("rerun")
    if beside.exists():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise PiezovizError("the rerun command is not installed: pip install rerun-sdk")
    return found


class WebServer:
    """``rerun --serve-web`` on 127.0.0.1 as a subprocess: a gRPC proxy and the web viewer.

    ``files``: recordings the server serves from disk (none: it relays what
    SDKs send to :attr:`grpc_url`).  Stop it with :meth:`stop` (or ``with``).
    """

    def __init__(self, *files: Path, web_port: int = 0, grpc_port: int = 0) -> None:
        self.web_port = web_port or free_port()
        self.grpc_port = grpc_port or free_port()
        env = dict(os.environ, CI=os.environ.get("CI", "1"))
        self._proc = subprocess.Popen(
            [
                rerun_cli(),
                "--serve-web",
                "--bind",
                LOOPBACK,
                "--port",
                str(self.grpc_port),
                "--web-viewer-port",
                str(self.web_port),
                *map(str, files),
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
            start_new_session=True,  # its own process group: stop() ends all of it
        )
        try:
            wait_for_port(self.grpc_port, SERVE_START_TIMEOUT, self._proc, what="the rerun server")
            wait_for_port(self.web_port, SERVE_START_TIMEOUT, self._proc, what="the rerun server")
        except BaseException:
            self.stop()
            raise

    @property
    def pid(self) -> int:
        return self._proc.pid

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{LOOPBACK}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The address to open in a browser."""
        from urllib.parse import quote

        return f"http://{LOOPBACK}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def stop(self) -> None:
        """End the server and anything it started (its process group)."""
        if self._proc.poll() is None:
            self._signal(signal.SIGTERM)
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGKILL)
                self._proc.wait(timeout=5.0)

    def _signal(self, signum: int) -> None:
        try:
            os.killpg(self._proc.pid, signum)
        except (ProcessLookupError, PermissionError):
            self._proc.send_signal(signum)

    def __enter__(self) -> WebServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def spawn_viewer(port: int) -> subprocess.Popen[bytes]:
    """rerun's native viewer, taking recordings on 127.0.0.1:``port``, ready when this returns.

    rerun's own spawn listens on every interface and has no option to say otherwise; its
    CLI has (``--bind``).  The viewer runs in a session of its own, so that its window stays
    open after the run, as a spawned viewer's does, and holds none of the command's output
    (a pipe of it would stay open as long as the window).
    """
    proc = subprocess.Popen(
        [
            rerun_cli(),
            "--bind",
            LOOPBACK,
            "--port",
            str(port),
            "--memory-limit",
            VIEWER_MEMORY_LIMIT,
            "--server-memory-limit",
            VIEWER_SERVER_MEMORY_LIMIT,
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, CI=os.environ.get("CI", "1"), RERUN_APP_ONLY="true"),
        start_new_session=True,
    )
    try:
        wait_for_port(port, SERVE_START_TIMEOUT, proc, what="the rerun viewer")
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return proc


def viewer_absent(url: str, timeout: float = VIEWER_PROBE_TIMEOUT) -> str | None:
    """Why nothing can take a recording at the viewer ``url`` (None: something listens).

    rerun's gRPC sink retries a viewer that is not there for seconds, logs Rust
    warnings on the terminal and fails the flush at the end; one TCP connection
    tells at once (a refusal on loopback is immediate).
    """
    from urllib.parse import urlsplit

    parts = urlsplit(url.removeprefix("rerun+").replace("rerun://", "http://", 1))
    host = parts.hostname or LOOPBACK
    try:
        port = parts.port or RERUN_GRPC_PORT
    except ValueError:
        return f"bad port in {url}"
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except OSError as exc:
        return exc.strerror or type(exc).__name__


def viewer_there(url: str, instead: str | None) -> bool:
    """Whether a viewer takes connections at ``url``; if not, one warning line saying so and
    where the recording goes ``instead`` (None: nowhere)."""
    why = viewer_absent(url)
    if why is None:
        return True
    rest = (
        f"recording only to {instead}"
        if instead
        else "nothing is recorded (add --save FILE.rrd to keep a recording)"
    )
    warn(f"no rerun viewer at {url} ({why}); {rest}")
    return False


def warn(text: str) -> None:
    """One warning line on stderr."""
    print(f"piezoviz: warning: {text}", file=sys.stderr, flush=True)


class OpenSink:
    """A recording stream attached to the sinks of a :class:`SinkSpec`.

    :attr:`stream` is the ``rerun.RecordingStream`` to log to; :meth:`close`
    sends ``final_blueprint`` (a live layout's whole one, so that the finished
    recording shows everything), flushes the stream, writes the file's footer
    and (with ``--serve-web``) keeps serving until Ctrl-C when ``linger`` is true.  A
    viewer given by ``--rerun-connect`` that is not there is left out with one warning line;
    :attr:`recording` is false when no sink is left (the stream then goes
    nowhere, and a caller may skip logging).

    ``split_viewer``: a viewer beside a file gets a stream of its own, :attr:`viewer_stream`
    (the same recording id), so that a caller can send the file everything and the viewer
    only what its views draw (rerun's sinks of one stream all get the same); :attr:`stream`
    then goes to the file only.  Without it (or without both), :attr:`viewer_stream` is
    None and :attr:`stream` feeds every sink.
    """

    def __init__(
        self,
        spec: SinkSpec,
        *,
        application_id: str = "piezoviz",
        recording_name: str | None = None,
        blueprint: rrb.Blueprint | None = None,
        recording_id: str | None = None,
        final_blueprint: rrb.Blueprint | None = None,
        split_viewer: bool = False,
    ) -> None:
        import uuid

        import rerun as rr

        self.spec = spec
        #: The layout sent when the recording ends (None: the one it opened with stays).
        self.final_blueprint = final_blueprint
        self._viewer_keeps_layout = False  # see keep_viewer_layout
        self.server: WebServer | None = None
        #: The native viewer spawned (``--spawn``); it stays open after the recording ends.
        self.viewer: subprocess.Popen[bytes] | None = None
        split = split_viewer and spec.save is not None and spec.viewer
        recording_id = recording_id or (str(uuid.uuid4()) if split else None)

        def open_stream() -> rr.RecordingStream:
            return rr.RecordingStream(
                application_id,
                recording_id=recording_id,
                batcher_config=rr.ChunkBatcherConfig(flush_tick=0.02),
            )

        self.stream: rr.RecordingStream = open_stream()
        #: The viewers' own stream beside a file's (``split_viewer``), else None.
        self.viewer_stream: rr.RecordingStream | None = None
        files: list[Any] = []
        if spec.save is not None:
            files.append(rr.FileSink(str(spec.save)))
        sinks: list[Any] = []
        self.recording = True
        if spec.connect:
            others = spec.save or spec.spawn or spec.serve_web
            if viewer_there(spec.connect, "the other sinks" if others else None):
                sinks.append(rr.GrpcSink(spec.connect))
        if spec.spawn:
            check_display()
            port = free_port()
            self.viewer = spawn_viewer(port)
            sinks.append(rr.GrpcSink(f"rerun+http://{LOOPBACK}:{port}/proxy"))
        if spec.serve_web:
            self.server = WebServer(web_port=spec.web_port, grpc_port=spec.grpc_port)
            sinks.append(rr.GrpcSink(self.server.grpc_url))
        if not files and not sinks and not spec.connect:
            raise UsageError(
                "piezoviz: no rerun sink: give --save, --spawn, --connect or --serve-web"
            )
        if split and sinks:
            self.viewer_stream = open_stream()
            self.viewer_stream.set_sinks(*sinks, default_blueprint=blueprint)
            sinks = []
        sinks = files + sinks
        if not sinks:  # the viewer asked for is not there: the stream goes nowhere
            self.recording = False
            sinks.append(rr.FileSink(os.devnull))
        self.stream.set_sinks(*sinks, default_blueprint=blueprint)
        for stream in self.streams:
            if blueprint is not None:
                stream.send_blueprint(blueprint, make_active=True, make_default=True)
            if recording_name:
                stream.send_recording_name(recording_name)

    @property
    def streams(self) -> list[rr.RecordingStream]:
        """Every stream of the recording: :attr:`stream`, and :attr:`viewer_stream` if any."""
        return [self.stream] if self.viewer_stream is None else [self.stream, self.viewer_stream]

    def send_blueprint(self, blueprint: rrb.Blueprint, final: rrb.Blueprint | None = None) -> None:
        """Replace the layout (a monitor that found a new bench), and the one the recording
        ends with (``final``, when given)."""
        for stream in self.streams:
            stream.send_blueprint(blueprint, make_active=True, make_default=True)
        if final is not None:
            self.final_blueprint = final

    def keep_viewer_layout(self) -> None:
        """Leave a viewer on the layout it has when the recording ends: the final layout
        goes only to a stream that records to a file (a viewer fed by the file's own stream
        still gets it: one stream's sinks all get the same)."""
        self._viewer_keeps_layout = True

    def close(self, *, linger: bool = False) -> None:
        """Flush and close; with a web server and ``linger``, serve until Ctrl-C first."""
        if self.final_blueprint is not None:
            streams = self.streams
            if self._viewer_keeps_layout:  # the file's stream only
                streams = [self.stream] if self.spec.save is not None else []
            for stream in streams:
                stream.send_blueprint(self.final_blueprint, make_active=True, make_default=True)
            self.final_blueprint = None
        for stream in self.streams:
            try:
                stream.flush(timeout_sec=30.0)
            except RuntimeError as exc:  # a viewer that went away: the other sinks have it all
                warn(f"the rerun viewer did not take the whole recording: {exc}")
        if self.server is not None and linger:
            try:  # Ctrl-C may come as soon as the line is out
                print(f"serving the web viewer at {self.server.url} (Ctrl-C to stop)", flush=True)
                while self.server._proc.poll() is None:
                    time.sleep(0.2)
            except KeyboardInterrupt:
                pass
        for stream in self.streams:
            stream.disconnect()
        if self.server is not None:
            self.server.stop()

    def __enter__(self) -> OpenSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.close(linger=exc_type is None)


def open_sink(
    spec: SinkSpec,
    *,
    application_id: str = "piezoviz",
    recording_name: str | None = None,
    blueprint: rrb.Blueprint | None = None,
    final_blueprint: rrb.Blueprint | None = None,
    split_viewer: bool = False,
) -> OpenSink:
    """Open a recording stream on the sinks of ``spec``; ``final_blueprint`` is the layout it
    ends with, ``split_viewer`` gives a viewer beside a file a stream of its own (see
    :class:`OpenSink`)."""
    return OpenSink(
        spec,
        application_id=application_id,
        recording_name=recording_name,
        blueprint=blueprint,
        final_blueprint=final_blueprint,
        split_viewer=split_viewer,
    )


#: mimalloc's (rerun's native allocator's) delay before freed pages go back to the OS.
PURGE_DELAY_ENV: Final = "MIMALLOC_PURGE_DELAY"
#: pyarrow's choice of allocator for its buffers (read when its default pool is first used).
ARROW_POOL_ENV: Final = "ARROW_DEFAULT_MEMORY_POOL"


def return_freed_memory_at_once() -> None:
    """Have a long-running recorder's allocators give freed memory back rather than keep it,
    unless the environment already chooses: call before rerun (and pyarrow) is imported.

    A recorder frees every batch's arrow buffers and encodings as fast as it makes them,
    from other threads than those that made them.  rerun's mimalloc returns freed pages
    after a delay (:data:`PURGE_DELAY_ENV`): set to 0.  pyarrow's own mimalloc pool keeps
    a working set of freed pages per thread: pyarrow takes the system allocator instead
    (:data:`ARROW_POOL_ENV`).  A long recording's memory then stays flat (the monitor of
    ``benchmarks/soak.py``); the cost is in logging speed (``benchmarks/bench_viz.py
    --only recorded``).
    """
    os.environ.setdefault(PURGE_DELAY_ENV, "0")
    os.environ.setdefault(ARROW_POOL_ENV, "system")
