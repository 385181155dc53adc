"""The tables of a best-tuned comparison (scripts/tune_comparison.sh OUT_DIR): for each
example, one row per method and one column per delay, each cell the method's own gains
(trial 0) and the best of the search, with the margin of the best where it was searched.

Usage: python scripts/tune_comparison_table.py OUT_DIR
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pandas as pd

METHODS = ("paper", "pade", "predictor", "predictor_declared", "pid")


def outcome(row) -> str:
    """A trial's first scenario as a table cell: rms and ✓/✗, or the divergence time."""
    if row["s0_verdict"] == "diverged":
        return f"diverged {row['s0_diverged_at']:.3g} s"
    mark = "✓" if row["s0_verdict"] == "tracked" else "✗"
    return f"{row['s0_rms_error_last10s']:.3g} {mark}"


def searches(out: Path) -> list[dict]:
    found = []
    for folder in sorted(out.glob("example*-tau*")):
        match = re.fullmatch(r"example(\d)_(.+)-tau([0-9.]+)", folder.name)
        if not (match and folder.is_dir() and (folder / "tuning.md").is_file()):
            continue
        frame = pd.read_parquet(folder / "trials.parquet")
        done = frame[frame["state"] == "COMPLETE"]
        if done.empty:
            continue
        best = done.sort_values(["score", "number"]).iloc[0]
        own = frame[frame["number"] == 0].iloc[0]
        margin = None
        report = folder / "margin" / "margin.json"
        if report.is_file():
            result = json.loads(report.read_text())["margins"][0]
            margin = "none" if result["margin"] is None else f"{result['margin']:g} s"
            if result.get("first_fail") is not None:
                margin += f" ({result['first_fail']:g} s did not track)"
        found.append({"example": int(match.group(1)), "method": match.group(2),
                      "tau": float(match.group(3)), "trials": len(frame),
                      "own": outcome(own), "best": outcome(best),
                      "best_number": int(best["number"]),
                      "tracked": int((done["s0_verdict"] == "tracked").sum()),
                      "refused": int(frame["refused"].notna().sum()), "margin": margin})
    return found


def main(out: str) -> int:
    rows = searches(Path(out))
    if not rows:
        print("no search finished")
        return 1
    for example in sorted({r["example"] for r in rows}):
        mine = [r for r in rows if r["example"] == example]
        taus = sorted({r["tau"] for r in mine})
        print(f"\n**Example {example}**\n")
        print("| method | " + " | ".join(f"τ = {t:g} s" for t in taus) + " |")
        print("|---|" + "---|" * len(taus))
        for method in METHODS:
            cells = []
            for tau in taus:
                hit = [r for r in mine if r["method"] == method and r["tau"] == tau]
                if not hit:
                    cells.append("")
                    continue
                r = hit[0]
                own = "—" if method == "pid" else r["own"]
                text = (f"own gains: {own}; best of {r['trials']}: **{r['best']}** (trial "
                        f"{r['best_number']}; {r['tracked']} of {r['trials']} tracked"
                        f"{'; ' + str(r['refused']) + ' refused' if r['refused'] else ''})")
                if r["margin"] is not None:
                    text += f"; margin of the best: **{r['margin']}**"
                cells.append(text)
            if any(cells):
                print(f"| {method.replace('_', ' ')} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
