#!/usr/bin/env python3
"""A policy file's log-std head shifted by a constant: log_std'(x) = log_std(x) + c.

    python3 results/policy/bc-v3-logstd-shifted/make.py IN.safetensors OUT.safetensors C
    python3 results/policy/bc-v3-logstd-shifted/make.py IN.safetensors OUT.safetensors C0,C1,...,C6

The policy file documents log_std = log_std_min + (log_std_max - log_std_min) * sigmoid(raw)
(its `action_scaling` metadata); moving both bounds by C moves log_std by exactly C in every
state, so the weights stay as they are and only the metadata changes. The mean head is untouched:
the prior's actions are the input file's, bit for bit. Only the Sigma_pi of Eq. (12) changes
scale, keeping its learned state dependence. With one value per joint (comma-separated) the
file instead gains `log_std_shift`, which the loader adds to joint j's log-std after the bounds
(`worker/src/policy/io.rs`): each joint's Sigma_pi moves by its own factor."""
import json, struct, sys

src, dst, arg = sys.argv[1], sys.argv[2], sys.argv[3]
raw = open(src, "rb").read()
n = struct.unpack("<Q", raw[:8])[0]
header = json.loads(raw[8:8 + n])
meta = json.loads(header["__metadata__"]["pgcem_policy"])
if "," in arg:  # per joint: the file's log_std_shift, added after the bounds (issue 41)
    shift = [float(c) for c in arg.split(",")]
    if len(shift) != meta["act_dim"] or "log_std_shift" in meta:
        sys.exit(f"need {meta['act_dim']} shifts for a file without a log_std_shift, got {len(shift)}")
    meta["log_std_shift"] = shift
    meta["action_scaling"] += "; log_std[j] += log_std_shift[j] after the bounds"
    meta["training_revision"] += f"; per-joint log-std shift {arg} (results/policy/bc-v3-logstd-shifted/make.py)"
else:
    c = float(arg)
    meta["log_std_min"] += c
    meta["log_std_max"] += c
    meta["training_revision"] += f"; log-std bounds shifted by {c} (results/policy/bc-v3-logstd-shifted/make.py)"
header["__metadata__"]["pgcem_policy"] = json.dumps(meta, separators=(",", ":"))
text = json.dumps(header, separators=(",", ":")).encode()
text += b" " * (-len(text) % 8)  # the format pads the header to 8 bytes
open(dst, "wb").write(struct.pack("<Q", len(text)) + text + raw[8 + n:])
