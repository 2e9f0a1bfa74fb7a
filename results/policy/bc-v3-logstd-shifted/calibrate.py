#!/usr/bin/env python3
"""The log-std shift c that gives a learned log-std head the constant head's KL strength.

    python3 deploy/read_mcap.py EPISODE/plan.mcap --topic /plan/step | \
        python3 results/policy/bc-v3-logstd-shifted/calibrate.py [CONSTANT_LOG_STD]

Input: the /plan/step records of a PG-CEM episode run with the learned head (they log the prior's
post-squash mean `policy_mean` and pre-squash std `policy_std_pre_squash` per joint). On those
states, the KL weight of Eq. (12) is the per-step mean over the joints of Sigma_pi^-1, with
Sigma_pi = ((1 - mu^2) s)^2 + var_floor (the policy file's tanh push-forward, var_floor 1e-3).
Prints the median weight of the learned head, of a constant pre-squash log-std (default -1.2, the
clone's) on the same means, and the shift c (found by bisection) for which the learned head's
median equals the constant's: moving the head's log-std bounds by c (make.py) applies it."""
import json, math, statistics, sys

VAR_FLOOR = 1e-3
constant_log_std = float(sys.argv[1]) if len(sys.argv) > 1 else -1.2
rows = [json.loads(line) for line in sys.stdin if line.startswith("{")]
rows = [r for r in rows if "policy_std_pre_squash" in r]
if not rows:
    sys.exit("no /plan/step records with policy_std_pre_squash on stdin")


def median_weight(stds_of):
    return statistics.median(
        sum(1 / (((1 - m * m) * s) ** 2 + VAR_FLOOR) for m, s in zip(r["policy_mean"], stds_of(r))) / len(r["policy_mean"])
        for r in rows)


target = median_weight(lambda r: [math.exp(constant_log_std)] * len(r["policy_mean"]))
learned = median_weight(lambda r: r["policy_std_pre_squash"])
lo, hi = -5.0, 5.0  # the weight falls as c grows
for _ in range(60):
    c = (lo + hi) / 2
    if median_weight(lambda r: [s * math.exp(c) for s in r["policy_std_pre_squash"]]) > target:
        lo = c
    else:
        hi = c
print(f"steps {len(rows)}; median KL weight: learned head {learned:.1f}, constant log-std {constant_log_std} {target:.1f}")
print(f"shift c = {lo:.3f}")
