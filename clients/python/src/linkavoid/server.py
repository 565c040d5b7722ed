"""Starting and stopping a local `linkavoid-server` process (tests, demo, experiments, bench)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from types import TracebackType

from linkavoid.client import Client
from linkavoid.errors import ServerProcessError, ServiceError

__all__ = ["ServerProcess", "find_server_binary", "free_port", "repository_root"]

BINARY = "linkavoid-server"


def repository_root() -> Path:
    """The repository this package lives in (`clients/python/src/linkavoid` -> the root)."""
    return Path(__file__).resolve().parents[4]


def find_server_binary() -> Path:
    """The server binary to run.

    `$LINKAVOID_SERVER` if set, else `$CARGO_TARGET_DIR/release/linkavoid-server`, else
    `<repo>/target/release/linkavoid-server`.

    Raises:
        ServerProcessError: when the binary is missing, with how to build it.
    """
    explicit = os.environ.get("LINKAVOID_SERVER")
    if explicit:
        path = Path(explicit)
        if not path.is_file():
            raise ServerProcessError(f"LINKAVOID_SERVER={explicit} is not a file")
        return path
    target_dir = Path(os.environ.get("CARGO_TARGET_DIR") or repository_root() / "target")
    if not target_dir.is_absolute():
        target_dir = repository_root() / target_dir
    path = target_dir / "release" / BINARY
    if not path.is_file():
        raise ServerProcessError(
            f"the server binary {path} is missing: build it with "
            f"`cargo build --release -p {BINARY}` (or set LINKAVOID_SERVER to its path)"
        )
    return path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class ServerProcess:
    """A `linkavoid-server` child process on a free loopback port, healthy once started.

    Use it as a context manager: the server is started on entry (and waited for until its
    health check answers SERVING) and stopped on exit (SIGTERM, then SIGKILL).

    Args:
        binary: the server binary (default: [`find_server_binary`][]).
        port: the port (default: a free one).
        extra_args: more command-line arguments (e.g. `["--enable-echo"]`).
        startup_timeout: how long to wait for SERVING, s.
    """

    def __init__(
        self,
        binary: Path | None = None,
        *,
        port: int | None = None,
        extra_args: list[str] | None = None,
        startup_timeout: float = 20.0,
    ) -> None:
        self.binary = binary or find_server_binary()
        self.port = port or free_port()
        self.target = f"127.0.0.1:{self.port}"
        self.extra_args = list(extra_args or [])
        self.startup_timeout = startup_timeout
        self._process: subprocess.Popen[bytes] | None = None
        self._log = tempfile.TemporaryFile()

    def __enter__(self) -> ServerProcess:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()

    def command(self) -> list[str]:
        """The command line the server is started with."""
        return [str(self.binary), "--listen", self.target, *self.extra_args]

    def start(self) -> None:
        """Starts the server and waits until it is SERVING."""
        self._process = subprocess.Popen(
            self.command(), stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
        deadline = time.monotonic() + self.startup_timeout
        with Client(self.target, timeout=1.0) as client:
            while True:
                if self._process.poll() is not None:
                    raise ServerProcessError(
                        f"{' '.join(self.command())} exited with {self._process.returncode}:\n"
                        f"{self.log()}"
                    )
                try:
                    if client.health() == "SERVING":
                        return
                except ServiceError:
                    pass
                if time.monotonic() > deadline:
                    self.stop()
                    raise ServerProcessError(
                        f"the server at {self.target} was not SERVING after "
                        f"{self.startup_timeout} s:\n{self.log()}"
                    )
                time.sleep(0.05)

    def log(self) -> str:
        """What the server printed so far."""
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def stop(self) -> None:
        """Stops the server (SIGTERM, then SIGKILL after 5 s)."""
        process, self._process = self._process, None
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()

    def client(self, **kwargs: object) -> Client:
        """A client connected to this server."""
        return Client(self.target, **kwargs)  # type: ignore[arg-type]
