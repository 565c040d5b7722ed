"""Generates the Python stubs of the linkavoid.v1 API from `proto/` into `src/linkavoid/_proto/`.

Run from anywhere: `python clients/python/tools/generate_proto.py`. The stubs are committed (no
protoc at install time); `tests/test_proto_stubs.py` checks that regenerating changes nothing.

grpcio-tools writes `from linkavoid.v1 import linkavoid_pb2` into the service stubs: an absolute
import of the proto package, which would shadow our own `linkavoid` package. The stubs are
therefore laid out as `linkavoid._proto.v1` and every such import is rewritten to point there.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
PROTO_ROOT = REPO / "proto"
OUT_DIR = HERE.parent / "src" / "linkavoid" / "_proto"
PROTO_PACKAGE = "linkavoid/v1"
_IMPORT = re.compile(r"^(from|import) linkavoid\.v1\b", re.MULTILINE)
_INIT = '"""Generated stubs of the linkavoid.v1 API (tools/generate_proto.py); do not edit."""\n'


def proto_files(proto_root: Path = PROTO_ROOT) -> list[Path]:
    """The .proto files of the API, relative to `proto_root`, sorted."""
    return sorted(p.relative_to(proto_root) for p in (proto_root / PROTO_PACKAGE).glob("*.proto"))


def generate(out_dir: Path = OUT_DIR, proto_root: Path = PROTO_ROOT) -> list[Path]:
    """Writes the stubs into `out_dir` (replacing what was there) and returns the files written."""
    from grpc_tools import protoc  # dev dependency: only the generator needs it

    files = proto_files(proto_root)
    if not files:
        raise FileNotFoundError(f"no .proto files under {proto_root / PROTO_PACKAGE}")
    include = Path(protoc.__file__).parent / "_proto"  # the well-known types
    with tempfile.TemporaryDirectory() as tmp:
        args = [
            "grpc_tools.protoc",
            f"-I{proto_root}",
            f"-I{include}",
            f"--python_out={tmp}",
            f"--pyi_out={tmp}",
            f"--grpc_python_out={tmp}",
            *(str(f) for f in files),
        ]
        if protoc.main(args) != 0:
            raise RuntimeError(f"protoc failed: {' '.join(args)}")
        if out_dir.exists():
            shutil.rmtree(out_dir)
        target = out_dir / "v1"
        target.mkdir(parents=True)
        (out_dir / "__init__.py").write_text(_INIT)
        (target / "__init__.py").write_text(_INIT)
        written = [out_dir / "__init__.py", target / "__init__.py"]
        for generated in sorted((Path(tmp) / PROTO_PACKAGE).iterdir()):
            text = _IMPORT.sub(r"\1 linkavoid._proto.v1", generated.read_text())
            (target / generated.name).write_text(text)
            written.append(target / generated.name)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="output folder")
    args = parser.parse_args(argv)
    for path in generate(args.out):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
