#!/usr/bin/env bash
# The best-tuned comparison of docs/claims.md: one gain search (config/tuning/*.yaml) per
# example, method and delay, the same budget for every one, then the delay margin of each
# search's best gains when they track at its delay (bracketing and bisection to 0.05 s).
# Searches run in order and each is resumable: the same command picks up where it stopped.
#
# Usage:  bash scripts/tune_comparison.sh OUT_DIR [TRIALS (16)] [JOBS (2)]
#         python scripts/tune_comparison_table.py OUT_DIR     (the table of what finished)
set -u
out="${1:?usage: tune_comparison.sh OUT_DIR [TRIALS] [JOBS]}"
trials="${2:-16}"
jobs="${3:-2}"
dosc="${DOSC_ROS:-dosc-ros}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mkdir -p "$out"

search() {  # example method spec tau
    local example="$1" method="$2" spec="$3" tau="$4"
    local dir="$out/$spec-tau$tau"
    echo "$(date -u +%T) tune $spec tau=$tau" >>"$out/progress.log"
    "$dosc" tune "$here/config/tuning/$spec.yaml" --tau "$tau" --trials "$trials" \
        --jobs "$jobs" --out "$dir" >"$dir.log" 2>&1 || echo "tune failed: $spec $tau" >>"$out/progress.log"
    if grep -q 'verdict \*\*tracked\*\*' "$dir/tuning.md" 2>/dev/null && [[ ! -f "$dir/margin/margin.json" ]]; then
        echo "$(date -u +%T) margin $spec tau=$tau" >>"$out/progress.log"
        "$dosc" margin --example "$example" --config "$dir/best_params.yaml" --methods "$method" \
            --start "$tau" --resolution 0.05 --jobs 1 --out "$dir/margin" >"$dir.margin.log" 2>&1 \
            || echo "margin failed: $spec $tau" >>"$out/progress.log"
    fi
}

for tau in 0.1 0.5 1.0; do
    for example in 1 2; do
        for method in paper pade predictor pid; do
            search "$example" "$method" "example${example}_$method" "$tau"
        done
    done
done
for method in paper pade predictor pid; do
    search 2 "$method" "example2_$method" 2.0
done
for tau in 0.75 1.0; do
    search 1 predictor example1_predictor_declared "$tau"
done
echo "$(date -u +%T) done" >>"$out/progress.log"
