#!/usr/bin/env python3
"""A policy file's log-std head shifted by a constant: log_std'(x) = log_std(x) + c.

    python3 results/policy/bc-v3-logstd-shifted/make.py IN.safetensors OUT.safetensors C

The policy file documents log_std = log_std_min + (log_std_max - log_std_min) * sigmoid(raw)
(its `action_scaling` metadata); moving both bounds by C moves log_std by exactly C in every
state, so the weights stay as they are and only the metadata changes. The mean head is untouched:
the prior's actions are the input file's, bit for bit. Only the Sigma_pi of Eq. (12) changes
scale, keeping its learned state dependence."""
import json, struct, sys

src, dst, c = sys.argv[1], sys.argv[2], float(sys.argv[3])
raw = open(src, "rb").read()
n = struct.unpack("<Q", raw[:8])[0]
header = json.loads(raw[8:8 + n])
meta = json.loads(header["__metadata__"]["pgcem_policy"])
meta["log_std_min"] += c
meta["log_std_max"] += c
meta["training_revision"] += f"; log-std bounds shifted by {c} (results/policy/bc-v3-logstd-shifted/make.py)"
header["__metadata__"]["pgcem_policy"] = json.dumps(meta, separators=(",", ":"))
text = json.dumps(header, separators=(",", ":")).encode()
text += b" " * (-len(text) % 8)  # the format pads the header to 8 bytes
open(dst, "wb").write(struct.pack("<Q", len(text)) + text + raw[8 + n:])
