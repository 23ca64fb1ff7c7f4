#!/usr/bin/env python3
"""Paired comparison of the alignment ablation's estimates.

Reads the alignment.csv that `oanbv bench align` writes and prints a
markdown table: MPVPE means, and for each adjacent pair of the chain
part-mesh ICP < full-mesh ICP < initial guess only < unaligned the paired
mean difference per capture with a 95 % CI (normal, t ~ 1.96 for n >= 100),
the share of captures where the first is lower, and a sign test p-value.
Then the captures where part-mesh ICP is worse than full-mesh ICP by more
than 50 mm, with what distinguishes them.

Usage: scripts/align_paired.py RUN_DIR_OR_CSV [> paired.md]
"""
import csv
import math
import os
import sys


def load(path):
    if os.path.isdir(path):
        path = os.path.join(path, "alignment.csv")
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def mean(v):
    return sum(v) / len(v)


def paired(a, b):
    d = [x - y for x, y in zip(a, b)]
    n = len(d)
    m = mean(d)
    sd = math.sqrt(sum((x - m) ** 2 for x in d) / (n - 1)) if n > 1 else 0.0
    half = 1.96 * sd / math.sqrt(n) if n > 0 else 0.0
    lower = sum(1 for x in d if x < -1e-6)
    higher = sum(1 for x in d if x > 1e-6)
    # Two-sided sign test over the non-tied captures (normal approximation
    # with continuity correction; exact enough for n > 30).
    k = lower + higher
    if k == 0:
        p = 1.0
    else:
        z = (abs(lower - k / 2) - 0.5) / math.sqrt(k / 4)
        p = math.erfc(max(z, 0) / math.sqrt(2))
    return m, m - half, m + half, lower, higher, p


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    rows = load(sys.argv[1])
    if not rows:
        sys.exit("no rows in " + sys.argv[1])
    col = {
        "part-mesh ICP": "mpvpe_part_mm",
        "full-mesh ICP": "mpvpe_full_mm",
        "initial guess only": "mpvpe_guess_mm",
        "unaligned estimate": "mpvpe_unaligned_mm",
    }
    v = {k: [float(r[c]) for r in rows] for k, c in col.items()}
    n = len(rows)
    print(f"n = {n} captures\n")
    print("| estimate | mean MPVPE (mm) | median |")
    print("|---|---|---|")
    for k in col:
        s = sorted(v[k])
        print(f"| {k} | {mean(v[k]):.1f} | {s[n // 2]:.1f} |")
    print()
    print("| pair (A vs B) | mean A − B (mm) | 95 % CI | A lower / higher / tied | sign test p |")
    print("|---|---|---|---|---|")
    names = list(col)
    pairs = [(names[i], names[i + 1]) for i in range(3)] + [(names[0], names[2])]
    for a, b in pairs:
        m, lo, hi, lower, higher, p = paired(v[a], v[b])
        print(f"| {a} vs {b} | {m:+.1f} | [{lo:+.1f}, {hi:+.1f}] | "
              f"{lower} / {higher} / {n - lower - higher} | {p:.3g} |")
    worse = [r for r in rows
             if float(r["mpvpe_part_mm"]) > float(r["mpvpe_full_mm"]) + 50]
    print(f"\nCaptures where part-mesh ICP is worse than full-mesh ICP by more than "
          f"50 mm: {len(worse)}/{n}.\n")
    if worse:
        print("| trial | seed | visible keypoints | parts reported | P_tgt points | "
              "guess | full | part |")
        print("|---|---|---|---|---|---|---|---|")
        for r in sorted(worse, key=lambda r: float(r["mpvpe_full_mm"]) -
                        float(r["mpvpe_part_mm"])):
            print(f"| {r['trial']} | {r['seed']} | {float(r['keypoint_visibility']):.2f} | "
                  f"{r['n_parts']} | {r['n_target_points']} | "
                  f"{float(r['mpvpe_guess_mm']):.0f} | {float(r['mpvpe_full_mm']):.0f} | "
                  f"{float(r['mpvpe_part_mm']):.0f} |")
        allp = [int(r["n_parts"]) for r in rows]
        wp = [int(r["n_parts"]) for r in worse]
        at = [int(r["n_target_points"]) for r in rows]
        wt = [int(r["n_target_points"]) for r in worse]
        print(f"\nMean parts reported: {mean(wp):.1f} on these vs {mean(allp):.1f} on all; "
              f"mean P_tgt points: {mean(wt):.0f} vs {mean(at):.0f}.")


if __name__ == "__main__":
    main()
