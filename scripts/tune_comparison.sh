#!/usr/bin/env bash
# The best-tuned comparison of docs/claims.md: one gain search (config/tuning/*.yaml) per
# example, method and delay, the same budget for every one (the long delays first), then the
# delay margin of each search's best gains that track at its delay (bracketing and bisection
# to 0.05 s).
# Searches run in order and each is resumable: the same command picks up where it stopped.
#
# Usage:  bash scripts/tune_comparison.sh OUT_DIR [TRIALS (12)] [JOBS (2)]
#         python scripts/tune_comparison_table.py OUT_DIR     (the table of what finished)
set -u
out="${1:?usage: tune_comparison.sh OUT_DIR [TRIALS] [JOBS]}"
trials="${2:-12}"
jobs="${3:-2}"
dosc="${DOSC_ROS:-dosc-ros}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mkdir -p "$out"

search() {  # example method spec tau
    local spec="$3" tau="$4"
    local dir="$out/$spec-tau$tau"
    echo "$(date -u +%T) tune $spec tau=$tau" >>"$out/progress.log"
    "$dosc" tune "$here/config/tuning/$spec.yaml" --tau "$tau" --trials "$trials" \
        --jobs "$jobs" --out "$dir" >"$dir.log" 2>&1 || echo "tune failed: $spec $tau" >>"$out/progress.log"
}

margin() {  # example method spec tau: the margin of the search's best, if it tracks
    local example="$1" method="$2" spec="$3" tau="$4"
    local dir="$out/$spec-tau$tau"
    if grep -q 'verdict \*\*tracked\*\*' "$dir/tuning.md" 2>/dev/null && [[ ! -f "$dir/margin/margin.json" ]]; then
        echo "$(date -u +%T) margin $spec tau=$tau" >>"$out/progress.log"
        "$dosc" margin --example "$example" --config "$dir/best_params.yaml" --methods "$method" \
            --start "$tau" --resolution 0.05 --jobs 1 --out "$dir/margin" >"$dir.margin.log" 2>&1 \
            || echo "margin failed: $spec $tau" >>"$out/progress.log"
    fi
}

# The searches, the long delays first (where the paper's gains fail), then the margins.
cases=()
for tau in 1.0 0.5; do
    for example in 1 2; do
        for method in paper pade predictor pid; do
            cases+=("$example $method example${example}_$method $tau")
        done
    done
done
for method in paper pade predictor pid; do
    cases+=("2 $method example2_$method 2.0")
done
for tau in 0.75 1.0; do
    cases+=("1 predictor example1_predictor_declared $tau")
done
for example in 1 2; do
    for method in paper pade predictor pid; do
        cases+=("$example $method example${example}_$method 0.1")
    done
done
for case in "${cases[@]}"; do
    # shellcheck disable=SC2086
    search $case
done
for case in "${cases[@]}"; do
    # shellcheck disable=SC2086
    margin $case
done
echo "$(date -u +%T) done" >>"$out/progress.log"
