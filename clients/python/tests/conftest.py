"""Fixtures: the real server binary, started once per session on a free port, and the core in
process."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from linkavoid import Client, Controller, ServerProcess, ServerProcessError
from linkavoid.reference import ReferenceModel
from linkavoid.server import find_server_binary


@pytest.fixture(scope="session")
def server() -> Iterator[ServerProcess]:
    """`linkavoid-server --enable-echo` on a free loopback port, stopped at the end."""
    try:
        binary = find_server_binary()
    except ServerProcessError as error:
        pytest.fail(str(error), pytrace=False)
    with ServerProcess(binary, extra_args=["--enable-echo"]) as process:
        yield process


@pytest.fixture(scope="session")
def client(server: ServerProcess) -> Iterator[Client]:
    with server.client() as c:
        yield c


@pytest.fixture(scope="session")
def reference_model() -> Iterator[ReferenceModel]:
    model = ReferenceModel()
    yield model
    model.close()


@pytest.fixture(scope="session")
def controller() -> Controller:
    """The core in process, the shipped iiwa14."""
    return Controller("iiwa14")


@pytest.fixture(scope="session", params=["service", "in process"])
def stepper(request: pytest.FixtureRequest, client: Client, controller: Controller):
    """Each of the two ways to step, for tests that must hold for both."""
    return client if request.param == "service" else controller
