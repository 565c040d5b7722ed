"""The server process helper and the robot description the service gives."""

from __future__ import annotations

import pytest

from linkavoid import Client, ServerProcessError
from linkavoid.reference import DEFAULT_PARAMS, ReferenceModel
from linkavoid.server import find_server_binary


def test_a_missing_binary_fails_with_how_to_build_it(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("LINKAVOID_SERVER", str(tmp_path / "nothing-here"))
    with pytest.raises(ServerProcessError, match="LINKAVOID_SERVER"):
        find_server_binary()
    monkeypatch.delenv("LINKAVOID_SERVER")
    monkeypatch.setenv("CARGO_TARGET_DIR", str(tmp_path))
    with pytest.raises(ServerProcessError, match="cargo build --release -p linkavoid-server"):
        find_server_binary()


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
