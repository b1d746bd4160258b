"""Calibration of a sweep's kept effect sizes: the truth's PIT under each posterior (issue 11).

    python bench/sweep_calibration.py docs/sweeps/FILE.csv [FILE.csv ...]

Reads ``bayes-sideswipe sweep --out`` CSVs (rows pooled across files) and prints
``sweep.calibration_lines``: per effect, size and parameter, the PITs by fifths,
the share outside [0.05, 0.95] (a 90 % interval's misses) and a KS p-value
against the uniform. CSVs written before the ``pit`` column (session 28) have
only each size's median and 90 % interval; for them the PIT is approximated
as Phi((truth - median) / sd) with sd = interval width / 3.29 (a Normal
posterior), and the line says so.
"""

import csv
import re
import sys

from scipy import stats

from bayes_sideswipe import sweep


def approximate_pit(row):
    truth = {k: v * float(row["size"]) for k, v in sweep.MODERATE[row["effect"]].items()}
    found = re.findall(r"(\w+) ([-\d.e]+) \[([-\d.e]+), ([-\d.e]+)\]", row.get("sizes", ""))
    return {k: float(stats.norm.cdf((truth[k] - float(m)) * 3.29 / (float(b) - float(a))))
            for k, m, a, b in found if k in truth}


def main(paths):
    rows, approximated = [], False
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                if row["kept"] != "True":
                    row["pit"] = ""
                elif "pit" not in row:
                    row["pit"], approximated = sweep.format_pit(approximate_pit(row)), True
                rows.append(row)
    for r in rows:
        r["size"] = float(r["size"])
    if approximated:
        print("(PIT approximated from each median and 90 % interval as a Normal posterior: no pit column)")
    lines = sweep.calibration_lines(rows)
    print("\n".join(lines) if lines else "no kept effect sizes recorded (CSVs before session 21 have no sizes column)")


if __name__ == "__main__":
    main(sys.argv[1:])
