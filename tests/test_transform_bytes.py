"""``/truth/tf`` and ``/nav/tf`` are serialised from the pose's own submessages (``codecs.transform_bytes``):
the bytes protobuf gives for the ``FrameTransform`` built field by field, for every kind of value proto3
treats apart (zero, which it leaves out, minus zero, which it keeps, NaN, infinities, tiny and huge
numbers) and every time (0, whole seconds, nanoseconds only)."""

from __future__ import annotations

import math
import random

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

from tools.capture.codecs import stamp, transform_bytes

SPECIAL = [0.0, -0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 5e-324, 1e308, 0.5]
TIMES = [0, 1, 999_999_999, 1_000_000_000, 1_700_000_000_000_000_000, 2**63 - 1, 123_456_789_012]


def _by_protobuf(pose: PoseInFrame, child: str, t_ns: int) -> bytes:
    msg = FrameTransform(parent_frame_id="enu", child_frame_id=child)
    stamp(msg, t_ns)
    msg.translation.CopyFrom(pose.pose.position)
    msg.rotation.CopyFrom(pose.pose.orientation)
    return msg.SerializeToString()


def test_transform_bytes_are_protobufs():
    rng = random.Random(5)
    for k in range(4000):
        pose = PoseInFrame(frame_id="enu")
        values = [rng.choice(SPECIAL) if rng.random() < 0.5 else rng.uniform(-1e4, 1e4) for _ in range(7)]
        p, q = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z = values[:3]
        q.x, q.y, q.z, q.w = values[3:]
        t_ns = rng.choice(TIMES) if k % 3 else rng.getrandbits(rng.randint(1, 63))
        for child in ("truth", "nav"):
            assert transform_bytes(pose, child, t_ns) == _by_protobuf(pose, child, t_ns), (values, t_ns)


def test_an_untouched_pose_gives_empty_translation_and_rotation_as_protobuf_does():
    pose = PoseInFrame(frame_id="enu")
    for t_ns in TIMES:
        assert transform_bytes(pose, "nav", t_ns) == _by_protobuf(pose, "nav", t_ns)
