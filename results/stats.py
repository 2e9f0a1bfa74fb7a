"""Small statistics shared by the results scripts: the Wilson interval of a success rate, Newcombe's
interval of the difference of two rates, and the exact McNemar test of paired episodes.

Every suite draws episode k of every cell from the same seed, so two cells of one suite meet the
same start states and can be compared pair by pair (McNemar); the unpaired Newcombe interval is
given beside it for readers who compare with the paper's (unpaired) numbers."""
import math


def wilson(k, n, z=1.96):
    """Wilson score 95 % interval of k successes in n trials."""
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def rate(episodes):
    """'k/n = p% [lo%-hi%]' (Wilson 95 %) for episode records with a `success` field; '-' for none."""
    k, n = sum(e["success"] for e in episodes), len(episodes)
    if n == 0:
        return "-"
    lo, hi = wilson(k, n)
    return f"{k}/{n} = {k / n:.0%} [{lo:.0%}-{hi:.0%}]"


def newcombe_diff(k1, n1, k2, n2):
    """Newcombe's hybrid-score 95 % interval (method 10) of p1 - p2 for independent samples."""
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson(k1, n1)
    l2, u2 = wilson(k2, n2)
    d = p1 - p2
    return d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2), d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)


def mcnemar_p(b, c):
    """Exact two-sided McNemar p-value for b and c discordant pairs (binomial, p = 1/2)."""
    n, k = b + c, min(b, c)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def fmt_p(p):
    return f"{p:.3f}" if p >= 0.001 else "< 0.001"
