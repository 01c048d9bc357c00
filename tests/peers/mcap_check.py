"""Reads an AirSwarm recording with readers nobody here wrote: Foxglove's `mcap` package (with
`mcap-ros2-support`, which decodes CDR from the ros2msg schemas in the file) and `rosbags`
(which parses the same schemas with its own msg parser). Prints one JSON line: per topic its
schema, encoding, count and the first and last messages decoded.
Usage: mcap_check.py FILE.mcap"""
import json, math, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

path = sys.argv[1]


def plain(m, depth=0):
    """A decoded message as JSON-able values; long byte arrays as their length."""
    if isinstance(m, (bytes, bytearray, memoryview)):
        return {"bytes": len(m)}
    if isinstance(m, (list, tuple)):
        return [plain(v, depth + 1) for v in m] if len(m) <= 64 else {"items": len(m)}
    if hasattr(m, "__slots__") or hasattr(m, "__dict__"):
        names = getattr(m, "__slots__", None) or [k for k in vars(m) if not k.startswith("_")]
        return {k: plain(getattr(m, k), depth + 1) for k in names}
    if isinstance(m, float) and not math.isfinite(m):
        return str(m)  # NaN means "unknown" in BatteryState; JSON has no NaN
    return m


out = {}
schemas = {}
with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    summary = reader.get_summary()
    out["profile"] = reader.get_header().profile
    for schema, channel, message, decoded in reader.iter_decoded_messages():
        t = out.setdefault(channel.topic, {"schema": schema.name, "schema_encoding": schema.encoding,
                                           "message_encoding": channel.message_encoding, "count": 0,
                                           "qos": channel.metadata.get("offered_qos_profiles", "")})
        t["count"] += 1
        if t["count"] == 1:
            t["first"] = plain(decoded)
            t["first_log_time_ns"] = message.log_time
        t["last"] = plain(decoded)
        schemas[schema.name] = schema.data.decode()
    out["statistics_messages"] = summary.statistics.message_count if summary and summary.statistics else None

# rosbags: register every schema from the file and decode one message of each type with it.
store = get_typestore(Stores.EMPTY)
for name, text in schemas.items():
    store.register(get_types_from_msg(text, name))
decoded_by_rosbags = {}
with open(path, "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages():
        if channel.topic in decoded_by_rosbags:
            continue
        msg = store.deserialize_cdr(message.data, schema.name)
        decoded_by_rosbags[channel.topic] = type(msg).__name__
out["rosbags"] = decoded_by_rosbags
print(json.dumps(out))
