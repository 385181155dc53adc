#!/usr/bin/env bash
# The main job: run the example simulation and write its results.
# Extra arguments are passed on to `dosc-ros run`.
#
# Output folder: results/main for the default delay, results/main-tau<TAU> when --tau TAU
# is given (so runs of several delays sit side by side); a rerun of the same delay
# replaces its folder. An --out of your own wins. DOSC_RESULTS moves results/ elsewhere.
# ROS_DOMAIN_ID: the one set in the environment, else a random one in 1..100; the first
# line says which.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

if [[ -n "${ROS_DOMAIN_ID:-}" ]]; then
    domain_note="set in the environment"
else
    ROS_DOMAIN_ID="$((RANDOM % 100 + 1))"
    domain_note="random, none was set; set ROS_DOMAIN_ID to choose"
fi
export ROS_DOMAIN_ID
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND="${MPLBACKEND:-Agg}"

tau=""
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    case "${args[i]}" in
        --tau) tau="${args[i + 1]:-}" ;;
        --tau=*) tau="${args[i]#--tau=}" ;;
    esac
done
results="${DOSC_RESULTS:-results}"
out="$results/main${tau:+-tau$tau}"
echo "[main] ROS_DOMAIN_ID=$ROS_DOMAIN_ID ($domain_note), writing $out" >&2

# shellcheck source=scripts/bootstrap.sh
source scripts/bootstrap.sh

exec "$DOSC_VENV/bin/dosc-ros" run --example 1 --tau 0.1 --out "$out" --overwrite "$@"
