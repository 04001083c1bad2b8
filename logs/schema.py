"""The telemetry schemas: the project's .proto files (logs/proto/twfleet), compiled at import.

protoc (from grpcio-tools) compiles them into a FileDescriptorSet in a temporary directory; the
message classes are built from it with protobuf's message factory, so there is no generated
code to keep in step. Foxglove messages come from foxglove-schemas-protobuf.

``CHANNELS`` maps a channel name (the last chunk of a bus key) to its message class.
"""

from __future__ import annotations

import tempfile
from functools import cache
from pathlib import Path

from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PROTO_DIR = Path(__file__).with_name("proto")
PROTO_FILES = tuple(sorted(p.name for p in (PROTO_DIR / "twfleet").glob("*.proto")))


class SchemaError(RuntimeError):
    pass


def _compile() -> descriptor_pb2.FileDescriptorSet:
    from grpc_tools import protoc  # the protoc compiler, in-process

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "twfleet.desc"
        args = [
            "protoc",
            f"-I{PROTO_DIR}",
            f"--descriptor_set_out={out}",
            *(f"twfleet/{name}" for name in PROTO_FILES),
        ]
        if protoc.main(args) != 0:
            raise SchemaError(f"protoc failed on {PROTO_DIR}/twfleet ({', '.join(PROTO_FILES)})")
        return descriptor_pb2.FileDescriptorSet.FromString(out.read_bytes())


@cache
def _classes() -> dict[str, type]:
    pool = descriptor_pool.DescriptorPool()
    out: dict[str, type] = {}
    files = _compile().file
    for fd in files:
        pool.Add(fd)
    for fd in files:
        for m in fd.message_type:
            desc = pool.FindMessageTypeByName(f"{fd.package}.{m.name}")
            out[m.name] = message_factory.GetMessageClass(desc)
    return out


_C = _classes()
Clock = _C["Clock"]
State = _C["State"]
AircraftState = _C["AircraftState"]
Control = _C["Control"]
Tracking = _C["Tracking"]
WindSamples = _C["WindSamples"]
Event = _C["Event"]
TWCrossing = _C["TWCrossing"]
Horizon = _C["Horizon"]
Traffic = _C["Traffic"]
TrafficEntry = _C["TrafficEntry"]
AgentReport = _C["AgentReport"]
TargetWindow = _C["TargetWindow"]
Plan = _C["Plan"]
Applied = _C["Applied"]

# channel name (last chunk of the key) -> message class
CHANNELS: dict[str, type] = {
    "clock": Clock,
    "state": AircraftState,
    "control": Control,
    "applied": Applied,
    "tracking": Tracking,
    "horizon": Horizon,
    "traffic": Traffic,
    "report": AgentReport,
    "wind_samples": WindSamples,
    "events": Event,
    "tw_crossing": TWCrossing,
    "plan": Plan,
    "location": LocationFix,
    "pose": PoseInFrame,
}

__all__ = [
    "CHANNELS",
    "Applied",
    "AgentReport",
    "Horizon",
    "Traffic",
    "TrafficEntry",
    "AircraftState",
    "Clock",
    "Control",
    "Event",
    "Plan",
    "State",
    "TWCrossing",
    "TargetWindow",
    "Tracking",
    "WindSamples",
]
