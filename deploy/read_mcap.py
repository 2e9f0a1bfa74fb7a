#!/usr/bin/env python3
"""Check an episode log written by `pgcem` (planner/src/mcap_log.rs) with the
Python `mcap` package (pip install mcap).

Uses the streaming reader, so it also reads a file cut short by a crash or a
full disk (the seeking reader needs the summary section a crashed writer never
wrote): it stops at the first record it cannot read (cut, half-written, or with
a placeholder length) and keeps every complete record before it; a note on
stderr says where the file ends early.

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
except ImportError:
    sys.exit("needs the Python mcap package: pip install mcap")


def complete_records(f):
    """The records of an MCAP stream up to the first one that cannot be read."""
    records = StreamReader(f, skip_magic=False).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception as e:  # a cut or broken record: what came before is complete
            print(f"note: the file ends early at byte {f.tell()} ({type(e).__name__}: {e}); "
                  "read every complete record before it", file=sys.stderr)
            return
        yield record


def messages(path):
    """Yields (topic, log_time_ns, decoded JSON) in file order."""
    schemas, channels = {}, {}
    with open(path, "rb") as f:
        for record in complete_records(f):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                if channel.message_encoding != "json":
                    raise ValueError(f"{channel.topic}: encoding {channel.message_encoding}, expected json")
                yield channel.topic, record.log_time, json.loads(record.data)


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
