#!/usr/bin/env python3
"""Fail when colcon's test results show a package that ran no test, a failure, an error or a skip
nobody expects.

colcon counts pytest's "no tests ran" (exit 5) as success, and a skipped test passes: a package
whose tests silently vanished, or a test that skips because the workspace is not what it should be
(rclpy missing, ``ros2`` not on PATH), must not pass CI. The skips that are expected are listed in
EXPECTED_SKIPS with their reason. Reads the JUnit XML that colcon's pytest runs leave under build/.
"""

from __future__ import annotations

import fnmatch
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

# Packages that define no test of their own, and why.
NO_TESTS = {
    "hopper_msgs": "interface definitions only; hopper_common's test_interfaces_cross_process sends every type across processes",
    "tf2_msgs": "one standard interface (TFMessage) where no wheel serves it; hopper_sim's test_sim_node_outputs holds its "
                "type hash equal to Jazzy's and receives /tf",
}
# "<package>:<classname>::<test name>" patterns (fnmatch) of skips that are expected, and why.
EXPECTED_SKIPS: dict[str, str] = {
}


def skipped_tests(report: Path) -> list[tuple[str, str]]:
    """(``classname::name``, skip message) of every skipped test case in a JUnit report."""
    found = []
    for case in ET.parse(report).getroot().iter("testcase"):
        skip = case.find("skipped")
        if skip is not None:
            found.append((f"{case.get('classname')}::{case.get('name')}", skip.get("message", "")))
    return found


def unexpected_skips(package: str, skips: list[tuple[str, str]]) -> list[str]:
    return [f"{package}: {test} skipped unexpectedly ({message})" for test, message in skips
            if not any(fnmatch.fnmatchcase(f"{package}:{test}", pattern) for pattern in EXPECTED_SKIPS)]


def summarize(build_dir: Path) -> tuple[list[str], int]:
    problems: list[str] = []
    total = 0
    for package_dir in sorted(p for p in build_dir.iterdir() if p.is_dir()):
        if not (package_dir / "colcon_build.rc").exists():
            continue
        package = package_dir.name
        reports = list(package_dir.glob("pytest.xml")) + list(package_dir.glob("test_results/**/*.xml"))
        tests = failures = 0
        skips: list[tuple[str, str]] = []
        for report in reports:
            root = ET.parse(report).getroot()
            suites = [root] if root.tag == "testsuite" else root.iter("testsuite")
            for suite in suites:
                tests += int(suite.get("tests", 0))
                failures += int(suite.get("failures", 0)) + int(suite.get("errors", 0))
            skips += skipped_tests(report)
        total += tests
        print(f"{package}: {tests} tests, {failures} failed or errored, {len(skips)} skipped")
        if tests == 0 and package not in NO_TESTS:
            problems.append(f"{package} ran no test")
        if failures:
            problems.append(f"{package}: {failures} failed or errored")
        problems += unexpected_skips(package, skips)
    return problems, total


def main() -> int:
    build_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "build")
    problems, total = summarize(build_dir)
    for problem in problems:
        print(f"check_test_results: {problem}", file=sys.stderr)
    print(f"check_test_results: {total} tests in all, {'FAILED' if problems else 'ok'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
