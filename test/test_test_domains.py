"""The tests' ROS domains come from ``DOSC_TEST_DOMAINS`` (default 1..100 without the
user's own ``ROS_DOMAIN_ID``), each held by one test at a time (``conftest.py``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import DOMAIN_IDS, claim_domain_id, parse_domain_ids

HERE = Path(__file__).resolve().parent


def test_the_default_range_leaves_out_the_users_own_domain():
    assert parse_domain_ids(None) == list(range(1, 101))
    assert parse_domain_ids("", own="7") == [i for i in range(1, 101) if i != 7]
    assert parse_domain_ids(None, own="150") == list(range(1, 101))
    assert parse_domain_ids(None, own="not a number") == list(range(1, 101))


def test_a_given_range_is_taken_as_it_is():
    assert parse_domain_ids("10-40", own="20") == list(range(10, 41))
    assert parse_domain_ids("5, 7,20-22,7") == [5, 7, 20, 21, 22]
    assert parse_domain_ids("0-0") == [0]


@pytest.mark.parametrize("text, says", [
    ("ten-forty", "expected ids or ranges such as '10-40'"),
    ("40-10", "'40-10' is not a range within 0..232"),
    ("200-300", "'200-300' is not a range within 0..232"),
    ("1,,2", "expected ids or ranges"),
])
def test_a_malformed_range_is_refused_naming_the_variable(text, says):
    with pytest.raises(ValueError, match="DOSC_TEST_DOMAINS") as raised:
        parse_domain_ids(text)
    assert says in str(raised.value)


def test_each_id_is_held_by_one_claim_and_an_exhausted_range_says_so():
    # 231..232: outside the default range, so no other test run holds them.
    claims = [claim_domain_id([231, 232]) for _ in range(2)]
    try:
        assert sorted(domain for domain, _ in claims) == [231, 232]
        with pytest.raises(RuntimeError, match="no free ROS_DOMAIN_ID among "
                                               "DOSC_TEST_DOMAINS ids 231..232"):
            claim_domain_id([231, 232])
    finally:
        for _, handle in claims:
            handle.close()
    domain, handle = claim_domain_id([231, 232])    # released: free again
    handle.close()
    assert domain in (231, 232)


def test_the_fixture_takes_its_id_from_the_range(ros_domain):
    assert ros_domain in DOMAIN_IDS
    assert os.environ["ROS_DOMAIN_ID"] == str(ros_domain)
    print(f"took domain {ros_domain}; {len(DOMAIN_IDS)} ids, 7 in them: {7 in DOMAIN_IDS}")


def _pytest(env: dict) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("DOSC_TEST_DOMAINS",
                                                          "ROS_DOMAIN_ID")
           and not k.startswith("PYTEST_XDIST_")} | env     # not an xdist worker either
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider",
         f"{HERE / Path(__file__).name}::test_the_fixture_takes_its_id_from_the_range"],
        cwd=HERE.parent, env=env, capture_output=True, text=True, timeout=60)


def test_a_pytest_run_reads_the_range_and_the_users_domain_from_its_environment():
    given = _pytest({"DOSC_TEST_DOMAINS": "229-230", "ROS_DOMAIN_ID": "229"})
    assert given.returncode == 0, given.stdout + given.stderr
    assert ("took domain 229; 2 ids" in given.stdout
            or "took domain 230; 2 ids" in given.stdout), given.stdout
    default = _pytest({"ROS_DOMAIN_ID": "7"})
    assert default.returncode == 0, default.stdout + default.stderr
    assert "; 99 ids, 7 in them: False" in default.stdout, default.stdout
    bad = _pytest({"DOSC_TEST_DOMAINS": "40-10"})
    assert bad.returncode == pytest.ExitCode.USAGE_ERROR, bad.stdout + bad.stderr
    assert "DOSC_TEST_DOMAINS: '40-10' is not a range within 0..232" in bad.stderr
    assert "Traceback" not in bad.stderr
