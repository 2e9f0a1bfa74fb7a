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
median equals the constant's: moving the head's log-std bounds by c (make.py) applies it.
Then, per joint, the shifts c_j that give each joint the constant head's median Sigma_pi^-1
(`make.py IN OUT c_0,...,c_6` writes them as the file's `log_std_shift`)."""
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

# Per joint (issue 41): the mean over the joints above is dominated by the most confident
# joint, so one c leaves most joints far weaker than the constant head. For each joint j, the
# shift c_j for which the median over the states of joint j's Sigma_pi^-1 equals the
# constant head's on the same states (each joint's weight falls as c_j grows, state by state).
def joint_median(j, std_of):
    return statistics.median(1 / (((1 - r["policy_mean"][j] ** 2) * std_of(r)) ** 2 + VAR_FLOOR) for r in rows)


shifts = []
for j in range(len(rows[0]["policy_mean"])):
    goal = joint_median(j, lambda r: math.exp(constant_log_std))
    lo, hi = -8.0, 8.0
    for _ in range(60):
        c = (lo + hi) / 2
        if joint_median(j, lambda r: r["policy_std_pre_squash"][j] * math.exp(c)) > goal:
            lo = c
        else:
            hi = c
    shifts.append(lo)
    print(f"joint {j}: median Sigma_pi^-1 learned {joint_median(j, lambda r: r['policy_std_pre_squash'][j]):.2f}, "
          f"constant {goal:.2f}, c_{j} = {lo:.3f}")
print("per-joint shifts " + ",".join(f"{c:.3f}" for c in shifts))
