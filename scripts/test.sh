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

# Two passes (docs/development.md): the tests not marked `serial` on DOSC_TEST_WORKERS
# pytest-xdist workers (most tests wait on ROS processes and DDS discovery, not on the CPU),
# then the `serial` ones (real-time runs, timing under load) one at a time with nothing else
# of this run beside them. The every-module check counts both passes (DOSC_TEST_IMPORTS).
# DOSC_TEST_WORKERS=1: one plain pytest over everything, as before the passes.
workers="${DOSC_TEST_WORKERS:-3}"
[[ "$workers" =~ ^[0-9]+$ && "$workers" -ge 1 ]] || {
    echo "[test] DOSC_TEST_WORKERS: expected a whole number >= 1, got '$workers'" >&2; exit 2; }
pytest_pass() {     # pytest_pass NAME ARGS...: prints "[test] NAME: exit E, S s"; sets rc
    local name="$1" started=$SECONDS
    shift
    echo "[test] pytest ($name) $*" >&2
    "$DOSC_VENV/bin/python" -m pytest "$@"
    rc=$?
    echo "[test] $name: exit $rc, $((SECONDS - started)) s" >&2
}
if [[ "$workers" -eq 1 ]]; then
    pytest_pass "one pass" "$@"
    test_rc=$rc
else
    imports="$(mktemp "${TMPDIR:-/tmp}/dosc_ros_test_imports.XXXXXX")"
    trap 'rm -f "$imports"' EXIT
    export DOSC_TEST_IMPORTS="$imports"
    DOSC_TEST_PASS=parallel pytest_pass "parallel pass, $workers workers" \
        -n "$workers" --dist loadgroup "$@"
    parallel_rc=$rc
    # The serial pass follows unless the first was interrupted or broke, or failed under -x.
    exitfirst=0
    [[ " $* " == *" -x "* || " $* " == *" --exitfirst "* ]] && exitfirst=1
    serial_rc=5
    if [[ $parallel_rc -eq 0 || $parallel_rc -eq 5 ]] \
            || [[ $parallel_rc -eq 1 && $exitfirst -eq 0 ]]; then
        DOSC_TEST_PASS=serial pytest_pass "serial pass" "$@" -n 0
        serial_rc=$rc
    fi
    # A pass that selected no test (exit 5) is fine when the other ran some.
    if [[ $parallel_rc -eq 5 && $serial_rc -eq 5 ]]; then
        test_rc=5
    elif [[ $parallel_rc -eq 5 || $parallel_rc -eq 0 ]]; then
        test_rc=$(( serial_rc == 5 ? 0 : serial_rc ))
    else
        test_rc=$parallel_rc
    fi
fi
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
