"""The committed gRPC stubs are what `tools/generate_proto.py` makes from `proto/` today."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def _generator():
    spec = importlib.util.spec_from_file_location("generate_proto", TOOLS / "generate_proto.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["generate_proto"] = module
    spec.loader.exec_module(module)
    return module


def test_regenerating_the_stubs_changes_nothing(tmp_path: Path) -> None:
    pytest.importorskip("grpc_tools")
    generator = _generator()
    written = generator.generate(tmp_path / "_proto")
    committed = generator.OUT_DIR
    fresh = sorted(p.relative_to(tmp_path / "_proto") for p in written)
    on_disk = sorted(
        p.relative_to(committed)
        for p in committed.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )
    assert fresh == on_disk, "the set of generated files differs: run tools/generate_proto.py"
    for relative in fresh:
        assert (tmp_path / "_proto" / relative).read_text() == (committed / relative).read_text(), (
            f"{relative} is stale: run python clients/python/tools/generate_proto.py"
        )


def test_stubs_import_from_the_package_not_from_a_top_level_linkavoid_v1() -> None:
    from linkavoid._proto.v1 import linkavoid_pb2_grpc

    source = Path(linkavoid_pb2_grpc.__file__).read_text()
    assert "from linkavoid._proto.v1 import linkavoid_pb2" in source
    assert "from linkavoid.v1 import" not in source
    assert hasattr(linkavoid_pb2_grpc, "LinkAvoidanceStub")
