"""MCAP schemas: navhil's own protobuf messages (``navhil.proto``) and the protobuf file descriptor sets
that MCAP stores as schema data, for these and for the Foxglove well-known types the captures use."""

from __future__ import annotations

from google.protobuf import descriptor_pb2
from google.protobuf.descriptor import Descriptor, FileDescriptor

from tools.schemas.navhil_pb2 import Heading, Imu, Vector3

__all__ = ["Heading", "Imu", "Vector3", "file_descriptor_set"]


def file_descriptor_set(descriptor: Descriptor) -> bytes:
    """The serialized FileDescriptorSet of a message type and every file it imports (dependencies
    first), as MCAP's ``protobuf`` schema encoding asks for."""
    files: list[FileDescriptor] = []
    seen: set[str] = set()

    def visit(f: FileDescriptor) -> None:
        if f.name in seen:
            return
        seen.add(f.name)
        for dep in f.dependencies:
            visit(dep)
        files.append(f)

    visit(descriptor.file)
    fds = descriptor_pb2.FileDescriptorSet()
    for f in files:
        f.CopyToProto(fds.file.add())
    return fds.SerializeToString()
