#!/usr/bin/env python3
"""Independent check of holoplan session recordings: reads each MCAP file with the Python `mcap`
package (a reader nobody on holoplan wrote) and decodes every message with the protobuf schemas
embedded in the file (`mcap_protobuf.decoder.DecoderFactory`). Prints per-topic counts; exits
non-zero if any file fails to read, any message fails to decode, a decoded message's type is not
its schema's, or a file lacks the `holoplan` metadata record or any RPC call."""

import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def check(path):
    counts = Counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        if "holoplan" not in metadata:
            raise ValueError("no `holoplan` metadata record")
        for key in ("session_id", "session_seed", "effective_config", "server_version"):
            if key not in metadata["holoplan"]:
                raise ValueError(f"metadata lacks {key}")
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            name = type(decoded).DESCRIPTOR.full_name
            if name != schema.name:
                raise ValueError(f"{channel.topic}: decoded {name}, schema says {schema.name}")
            counts[channel.topic] += 1
    calls = sum(n for t, n in counts.items() if t.endswith("/request"))
    if calls == 0:
        raise ValueError("no recorded call")
    return counts


def main(paths):
    if not paths:
        print("usage: check-recordings.py FILE.mcap...", file=sys.stderr)
        return 2
    failed = 0
    for path in paths:
        try:
            counts = check(path)
        except Exception as e:  # any failure of the reader or a decoder fails the check
            print(f"FAIL {path}: {type(e).__name__}: {e}")
            failed += 1
            continue
        total = sum(counts.values())
        print(f"OK {path}: {total} messages decoded")
        for topic in sorted(counts):
            print(f"  {topic}: {counts[topic]}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
