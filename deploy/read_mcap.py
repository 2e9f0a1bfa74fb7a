#!/usr/bin/env python3
"""Check an episode log written by `pgcem` (planner/src/mcap_log.rs) with the
Python `mcap` package (pip install mcap).

Uses the streaming reader, so it also reads a file cut short by a crash (the
seeking reader needs the summary section a crashed writer never wrote).

    python3 deploy/read_mcap.py run/episode.mcap            # counts, first/last step, summary
    python3 deploy/read_mcap.py run/episode.mcap --topic /plan/step   # JSON lines
"""
import argparse
import json
import sys
from collections import Counter

try:
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message, Schema
    from mcap.exceptions import EndOfFile
except ImportError:
    sys.exit("needs the Python mcap package: pip install mcap")


def messages(path):
    """Yields (topic, log_time_ns, decoded JSON) in file order."""
    schemas, channels = {}, {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    if channel.message_encoding != "json":
                        raise ValueError(f"{channel.topic}: encoding {channel.message_encoding}, expected json")
                    yield channel.topic, record.log_time, json.loads(record.data)
        except EndOfFile:
            pass  # truncated file: everything before the cut has been read


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file")
    parser.add_argument("--topic", help="print this topic's messages as JSON lines")
    args = parser.parse_args()

    if args.topic:
        for topic, _, msg in messages(args.file):
            if topic == args.topic:
                print(json.dumps(msg))
        return

    counts, steps, summary = Counter(), [], None
    for topic, t, msg in messages(args.file):
        counts[topic] += 1
        if topic == "/plan/step":
            steps.append(msg)
        elif topic == "/episode/summary":
            summary = msg
    for topic, n in sorted(counts.items()):
        print(f"{topic}: {n} messages")
    if steps:
        first, last = steps[0], steps[-1]
        print(f"steps {first['step']}..{last['step']}, t = {first['t_s']:.3f}..{last['t_s']:.3f} s, "
              f"final pos err {last['pos_err_m']:.4f} m, ori err {last['ori_err_deg']:.2f} deg")
    if summary is None:
        print("no /episode/summary (episode did not finish, or the file was cut short)")
    else:
        print(f"summary: {summary['controller']} on {summary['object']} ({summary['condition']}), "
              f"success {summary['success']}, final pos err {summary['final_pos_err_m']:.4f} m")


if __name__ == "__main__":
    main()
