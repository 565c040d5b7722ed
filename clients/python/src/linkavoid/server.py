"""Starting and stopping a local `linkavoid-server` process (tests, demo, experiments, bench)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sysconfig
import tempfile
import time
from pathlib import Path
from types import TracebackType

from linkavoid.client import Client
from linkavoid.errors import ServerProcessError, ServiceError

__all__ = [
    "ServerProcess",
    "find_server_binary",
    "free_port",
    "installed_binary",
    "repository_root",
]

BINARY = "linkavoid-server"


def repository_root() -> Path:
    """The checkout this package's source lies in (`clients/python/src/linkavoid` -> the root).

    Meaningful only for a package used from its source (an editable install); an installed
    wheel lies in `site-packages`, where this is some unrelated folder.
    """
    return Path(__file__).resolve().parents[4]


def installed_binary() -> Path:
    """Where the wheel installs the server: beside the interpreter (the environment's `bin/`)."""
    return Path(sysconfig.get_path("scripts")) / BINARY


def _checkout_binary() -> Path | None:
    """In a checkout: `$CARGO_TARGET_DIR/release/linkavoid-server` or `<repo>/target/...`."""
    root = repository_root()
    if not (root / "Cargo.toml").is_file():
        return None
    target_dir = Path(os.environ.get("CARGO_TARGET_DIR") or root / "target")
    if not target_dir.is_absolute():
        target_dir = root / target_dir
    return target_dir / "release" / BINARY


def find_server_binary() -> Path:
    """The server binary to run: the first that exists of these.

    1. `$LINKAVOID_SERVER` (when set, it must exist);
    2. the one the wheel installed beside the interpreter ([`installed_binary`][]);
    3. `linkavoid-server` on `PATH`;
    4. for a package used from its checkout, the release build in the checkout's target folder.

    Raises:
        ServerProcessError: when there is none, with where it looked and how to get one.
    """
    explicit = os.environ.get("LINKAVOID_SERVER")
    if explicit:
        path = Path(explicit)
        if not path.is_file():
            raise ServerProcessError(f"LINKAVOID_SERVER={explicit} is not a file")
        return path
    installed = installed_binary()
    if installed.is_file():
        return installed
    on_path = shutil.which(BINARY)
    if on_path:
        return Path(on_path)
    checkout = _checkout_binary()
    if checkout is not None and checkout.is_file():
        return checkout
    looked = [str(installed), f"{BINARY} on PATH"] + ([str(checkout)] if checkout else [])
    raise ServerProcessError(
        f"the server binary {BINARY} is missing (looked at: {', '.join(looked)}): install the "
        f"linkavoid wheel, which carries it, or build it with "
        f"`cargo build --release -p {BINARY}` and put it on PATH (or set LINKAVOID_SERVER)"
    )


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
