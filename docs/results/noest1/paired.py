#!/usr/bin/env python3
"""Tables of docs/RESULTS.md "Planning without an estimate" from this folder.

Usage: python3 paired.py [DIR]   (DIR holds none/ and sim-noisy-gt/, each a
`oanbv bench --out` directory; default: this script's folder)

Prints, per family, estimator and method: success and R_vis at iterations
1..5 and their mean, with the peak over 1..5 and its 95 % CI (from
summary.json); then paired comparisons over the steps of iterations 1..5
(same family, trial, iteration): steps where only A / only B detects the
person, the exact two-sided sign-test p, and the mean R_vis difference
with its standard error.
"""
import csv
import json
import math
import os
import sys

ROOT = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__))
RUNS = ["none", "sim-noisy-gt"]


def rows(run):
    with open(os.path.join(ROOT, run, "bench.csv")) as f:
        out = {}
        for r in csv.DictReader(f):
            out[(r["family"], r["method"], int(r["trial"]), int(r["iteration"]))] = r
        return out


def sign_p(a, b):
    n, k = a + b, min(a, b)
    if n == 0:
        return 1.0
    p = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2 * p)


def main():
    print("| family | estimator | method | trials | success 1..5 | mean | R_vis 1..5 | mean |"
          " peak success [95 % CI] | peak R_vis [95 % CI] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run in RUNS:
        with open(os.path.join(ROOT, run, "summary.json")) as f:
            summary = json.load(f)
        for m in summary:
            its = m["iterations"][1:6]
            s = [100 * i["success"]["mean"] for i in its]
            v = [100 * i["r_vis"]["mean"] for i in its]
            ps, pv = m["peak"]["success"], m["peak"]["r_vis"]
            print(f"| {m['family']} | {run} | {m['method']} | {m['trials']} | "
                  f"{' / '.join(f'{x:.0f}' for x in s)} | {sum(s) / 5:.1f} | "
                  f"{' / '.join(f'{x:.0f}' for x in v)} | {sum(v) / 5:.1f} | "
                  f"{100 * ps['mean']:.1f} [{100 * ps['ci95'][0]:.1f}, {100 * ps['ci95'][1]:.1f}]"
                  f" @{m['peak']['success_iteration']} | "
                  f"{100 * pv['mean']:.1f} [{100 * pv['ci95'][0]:.1f}, {100 * pv['ci95'][1]:.1f}]"
                  f" @{m['peak']['r_vis_iteration']} |")
    data = {run: rows(run) for run in RUNS}
    op, paper, vol = ("oanbv+map+frame+mapped:elevation", "oanbv:elevation",
                      "volumetric:elevation")
    pairs = [(("none", op), ("sim-noisy-gt", op)), (("none", paper), ("sim-noisy-gt", paper)),
             (("none", op), ("none", vol)), (("none", op), ("sim-noisy-gt", vol)),
             (("none", paper), ("none", vol)), (("none", vol), ("sim-noisy-gt", vol)),
             (("sim-noisy-gt", op), ("sim-noisy-gt", vol))]
    print("\n| A | B | family | steps | only A | only B | p | R_vis A - B (points) |")
    print("|---|---|---|---|---|---|---|---|")
    for (ra, ma), (rb, mb) in pairs:
        for fam in ["indoor", "outdoor", "both"]:
            only_a = only_b = 0
            diffs = []
            for (f, m, t, it), a in data[ra].items():
                if m != ma or not 1 <= it <= 5 or (fam != "both" and f != fam):
                    continue
                b = data[rb].get((f, mb, t, it))
                if b is None:
                    continue
                sa, sb = a["success"] == "1", b["success"] == "1"
                only_a += sa and not sb
                only_b += sb and not sa
                diffs.append(100 * (float(a["r_vis"]) - float(b["r_vis"])))
            n = len(diffs)
            mean = sum(diffs) / n if n else 0.0
            sd = math.sqrt(sum((d - mean) ** 2 for d in diffs) / (n - 1)) if n > 1 else 0.0
            print(f"| {ra} {ma} | {rb} {mb} | {fam} | {n} | {only_a} | {only_b} | "
                  f"{sign_p(only_a, only_b):.2g} | {mean:+.1f} ± {sd / math.sqrt(max(n, 1)):.1f} |")


if __name__ == "__main__":
    main()
