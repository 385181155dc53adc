#!/usr/bin/env bash
# Lint (ruff) and test (pytest) dosc_ros. Extra arguments go to pytest, e.g.
#   bash scripts/test.sh -k packaging
#   bash scripts/test.sh -m "not slow"                        # the fast lane
#   DOSC_TEST_DOMAINS=10-40 bash scripts/test.sh              # the ROS domains tests may take
# (docs/development.md: the lanes, the domains, what CI runs)
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.." || exit 1
repo="$(pwd)"

# Keep DDS traffic on this machine, and away from other runs (tests may pick their own).
# A ROS_DOMAIN_ID set in the environment is kept; else a random one; the first line says which.
if [[ -n "${ROS_DOMAIN_ID:-}" ]]; then
    domain_note="set in the environment"
else
    ROS_DOMAIN_ID="$((RANDOM % 100 + 1))"
    domain_note="random, none was set"
fi
export ROS_DOMAIN_ID
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND="${MPLBACKEND:-Agg}"
echo "[test] ROS_DOMAIN_ID=$ROS_DOMAIN_ID ($domain_note)" \
     "ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE" >&2

# shellcheck source=scripts/bootstrap.sh
source scripts/bootstrap.sh || { echo "[test] bootstrap failed" >&2; exit 1; }

echo "[test] ruff check" >&2
"$DOSC_VENV/bin/ruff" check "$repo"
lint_rc=$?

echo "[test] pytest $*" >&2
"$DOSC_VENV/bin/python" -m pytest "$@"
test_rc=$?
if [[ $test_rc -eq 5 ]]; then
    echo "[test] FAILED: pytest collected no tests" >&2
fi

if [[ $lint_rc -ne 0 ]]; then
    echo "[test] FAILED: ruff found lint errors (exit $lint_rc)" >&2
fi
if [[ $lint_rc -ne 0 || $test_rc -ne 0 ]]; then
    [[ $test_rc -ne 0 ]] && exit "$test_rc"
    exit 1
fi
exit 0
