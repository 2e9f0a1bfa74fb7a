"""Small statistics shared by the results scripts: the Wilson interval of a success rate, Newcombe's
interval of the difference of two rates, and the exact McNemar test of paired episodes.

Every suite draws episode k of every cell from the same seed, so two cells of one suite meet the
same start states and can be compared pair by pair (McNemar); the unpaired Newcombe interval is
given beside it for readers who compare with the paper's (unpaired) numbers.

Checked against published cases: `python3 -m doctest results/stats.py`."""
import math


def wilson(k, n, z=1.96):
    """Wilson score 95 % interval of k successes in n trials.

    Newcombe (1998), Stat. Med. 17, 857, Table I: 81/263 -> 0.2553-0.3662.
    >>> [round(x, 4) for x in wilson(81, 263)]
    [0.2553, 0.3662]
    """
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
    """Newcombe's hybrid-score 95 % interval (method 10) of p1 - p2 for independent samples.

    Newcombe (1998), Stat. Med. 17, 873, Table II example (a): 56/70 - 48/80 -> 0.0524 to 0.3339.
    >>> [round(x, 4) for x in newcombe_diff(56, 70, 48, 80)]
    [0.0524, 0.3339]
    """
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson(k1, n1)
    l2, u2 = wilson(k2, n2)
    d = p1 - p2
    return d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2), d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)


def mcnemar_p(b, c):
    """Exact two-sided McNemar p-value for b and c discordant pairs (binomial, p = 1/2).

    1 against 9 (10 discordant pairs): 2 * (C(10, 0) + C(10, 1)) / 2**10 = 22 / 1024.
    >>> mcnemar_p(1, 9) == 22 / 1024
    True
    """
    n, k = b + c, min(b, c)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def fmt_p(p):
    return f"{p:.3f}" if p >= 0.001 else "< 0.001"
