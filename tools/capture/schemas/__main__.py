"""Regenerate ``navhil_pb2.py`` from ``navhil.proto`` (needs grpcio-tools, a dev dependency)."""

from __future__ import annotations

import sys
from pathlib import Path

from grpc_tools import protoc

HERE = Path(__file__).parent


def generate(out_dir: Path) -> Path:
    """Compile navhil.proto into ``out_dir``; return the generated module's path."""
    rc = protoc.main(["protoc", f"-I{HERE}", f"-I{Path(protoc.__file__).parent / '_proto'}",
                      f"--python_out={out_dir}", str(HERE / "navhil.proto")])
    if rc != 0:
        raise SystemExit(f"protoc failed ({rc})")
    return out_dir / "navhil_pb2.py"


if __name__ == "__main__":
    print(generate(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE))
