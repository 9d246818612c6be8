#!/usr/bin/env python3
"""Fail when colcon's test results show a package that ran no test, a failure or an error.

colcon counts pytest's "no tests ran" (exit 5) as success; a package whose tests silently vanished
must not pass CI. Reads the JUnit XML that colcon's pytest and ctest runs leave under build/.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def summarize(build_dir: Path) -> tuple[list[str], int]:
    problems: list[str] = []
    total = 0
    for package_dir in sorted(p for p in build_dir.iterdir() if p.is_dir()):
        if not (package_dir / "colcon_build.rc").exists():
            continue
        reports = list(package_dir.glob("pytest.xml")) + list(package_dir.glob("test_results/**/*.xml"))
        tests = failures = 0
        for report in reports:
            root = ET.parse(report).getroot()
            suites = [root] if root.tag == "testsuite" else root.iter("testsuite")
            for suite in suites:
                tests += int(suite.get("tests", 0))
                failures += int(suite.get("failures", 0)) + int(suite.get("errors", 0))
        total += tests
        print(f"{package_dir.name}: {tests} tests, {failures} failed or errored")
        if tests == 0:
            problems.append(f"{package_dir.name} ran no test")
        if failures:
            problems.append(f"{package_dir.name}: {failures} failed or errored")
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
