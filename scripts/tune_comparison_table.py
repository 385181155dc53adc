"""The table of a best-tuned comparison (scripts/tune_comparison.sh OUT_DIR): one row per
search that finished, with its best value, verdict and the margin of its best gains.

Usage: python scripts/tune_comparison_table.py OUT_DIR
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pandas as pd


def main(out: str) -> int:
    rows = []
    for folder in sorted(Path(out).glob("*-tau*")):
        if not folder.is_dir() or not (folder / "tuning.md").is_file():
            continue
        match = re.fullmatch(r"example(\d)_(.+)-tau([0-9.]+)", folder.name)
        frame = pd.read_parquet(folder / "trials.parquet")
        done = frame[frame["state"] == "COMPLETE"]
        if done.empty:
            continue
        best = done.sort_values(["score", "number"]).iloc[0]
        verdict = best["s0_verdict"]
        cell = (f"{best['s0_rms_error_last10s']:.3g} ({verdict})" if verdict != "diverged"
                else f"diverged {best['s0_diverged_at']:.3g} s")
        margin = ""
        report = folder / "margin" / "margin.json"
        if report.is_file():
            result = json.loads(report.read_text())["margins"][0]
            margin = f"{result['margin']:g} s" if result["margin"] is not None else "none"
        tracked = int((done["s0_verdict"] == "tracked").sum())
        rows.append({"example": match.group(1), "method": match.group(2),
                     "tau": float(match.group(3)), "trials": len(frame), "best": cell,
                     "tracked trials": tracked, "best trial": int(best["number"]),
                     "margin of the best": margin})
    table = pd.DataFrame(rows)
    if table.empty:
        print("no search finished")
        return 1
    table = table.sort_values(["example", "method", "tau"])
    print("| " + " | ".join(table.columns) + " |")
    print("|" + "---|" * len(table.columns))
    for _, row in table.iterrows():
        print("| " + " | ".join(str(v) for v in row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
