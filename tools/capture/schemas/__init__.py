"""navhil's own protobuf messages (``navhil.proto``, compiled into ``navhil_pb2.py``): the frames that have
no Foxglove well-known type. The schema data MCAP stores for them (a FileDescriptorSet) is made by
``mcap_protobuf.schema.build_file_descriptor_set``, as for the Foxglove types."""

from tools.capture.schemas.navhil_pb2 import Heading, Imu, Vector3

__all__ = ["Heading", "Imu", "Vector3"]
