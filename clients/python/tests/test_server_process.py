"""The server process helper and the robot description the service gives."""

from __future__ import annotations

import os

import pytest

from linkavoid import Client, ServerProcessError
from linkavoid import server as server_module
from linkavoid.reference import DEFAULT_PARAMS, ReferenceModel
from linkavoid.server import find_server_binary, installed_binary


def test_the_server_binary_is_the_one_the_wheel_installed(monkeypatch) -> None:
    monkeypatch.delenv("LINKAVOID_SERVER", raising=False)
    assert installed_binary().is_file(), "the wheel installs linkavoid-server beside python"
    assert find_server_binary() == installed_binary()


def test_the_server_binary_is_found_on_path(monkeypatch, tmp_path) -> None:
    monkeypatch.delenv("LINKAVOID_SERVER", raising=False)
    monkeypatch.setattr(server_module, "installed_binary", lambda: tmp_path / "not-installed")
    folder = tmp_path / "bin"
    folder.mkdir()
    fake = folder / "linkavoid-server"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{folder}{os.pathsep}{os.environ.get('PATH', '')}")
    assert find_server_binary() == fake


def test_a_missing_binary_fails_with_where_it_looked(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("LINKAVOID_SERVER", str(tmp_path / "nothing-here"))
    with pytest.raises(ServerProcessError, match="LINKAVOID_SERVER"):
        find_server_binary()
    monkeypatch.delenv("LINKAVOID_SERVER")
    monkeypatch.setattr(server_module, "installed_binary", lambda: tmp_path / "not-installed")
    monkeypatch.setattr(server_module, "_checkout_binary", lambda: None)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ServerProcessError, match=r"not-installed.*on PATH") as caught:
        find_server_binary()
    assert "cargo build --release -p linkavoid-server" in str(caught.value)


def test_health_is_serving(client: Client) -> None:
    assert client.health() == "SERVING"


def test_the_servers_defaults_are_the_specs(client: Client) -> None:
    """docs/step.md section 0 is the spec the reference follows; the server must agree."""
    assert client.robot_info().default_params == DEFAULT_PARAMS


def test_the_robot_description_matches_the_urdf(
    client: Client, reference_model: ReferenceModel
) -> None:
    robot = client.robot_info()
    assert robot.dof == reference_model.dof == 7
    assert [j.name for j in robot.joints] == reference_model.joint_names
    assert robot.lower.tolist() == pytest.approx(reference_model.lower.tolist())
    assert robot.upper.tolist() == pytest.approx(reference_model.upper.tolist())
    assert robot.velocity_limits.tolist() == pytest.approx(reference_model.velocity_limits.tolist())
    assert [r.name for r in client.robots()] == ["iiwa14"]
