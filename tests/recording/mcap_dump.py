"""An independent reader of gripctl's MCAP recordings for tests/recording.rs: the `mcap`
library and `mcap-ros2-support`'s ros2msg/CDR decoder (the Python packages Foxglove publishes),
which know nothing of microgrip's code. Prints one JSON object: the metadata records, the
summary's message counts, and every message decoded field by field."""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages


def as_plain(value):
    """A decoded message as JSON values, a nested message (an arm) as an object."""
    if hasattr(value, "__slots__"):
        return {k: as_plain(getattr(value, k)) for k in value.__slots__}
    return value


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        channels = {c.id: c.topic for c in summary.channels.values()}
        counts = {
            channels[cid]: n
            for cid, n in summary.statistics.channel_message_counts.items()
        }
        schemas = {s.name: s.encoding for s in summary.schemas.values()}
        chunks = len(summary.chunk_indexes)
        compression = sorted({c.compression for c in summary.chunk_indexes})
    messages = []
    for m in read_ros2_messages(path):
        messages.append(
            {
                "topic": m.channel.topic,
                "log_time": m.log_time_ns,
                "encoding": m.channel.message_encoding,
                "msg": as_plain(m.ros_msg),
            }
        )
    json.dump(
        {
            "metadata": metadata,
            "counts": counts,
            "schemas": schemas,
            "chunks": chunks,
            "compression": compression,
            "messages": messages,
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main(sys.argv[1])
