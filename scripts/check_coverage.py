"""Fail unless each named module's line coverage in a coverage.py JSON report reaches a floor.

    python scripts/check_coverage.py REPORT.json FLOOR_PERCENT PATH [PATH ...]

A PATH is a file or a folder of the package (``src/beltgrasp/pipeline.py``, ``src/beltgrasp/execution``):
a folder's files are pooled. CI uses it to keep the task cycle and the judge covered by the fast
suite (issue: "the task cycle in CI").
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    report, floor, paths = Path(argv[0]), float(argv[1]), argv[2:]
    files = json.loads(report.read_text())["files"]
    failed = False
    for path in paths:
        want = Path(path).as_posix().rstrip("/")
        hits = {f: d for f, d in files.items() if f == want or f.startswith(want + "/")}
        if not hits:
            print(f"coverage: {path} is not in {report} (was it measured?)", file=sys.stderr)
            failed = True
            continue
        covered = sum(d["summary"]["covered_lines"] for d in hits.values())
        total = sum(d["summary"]["num_statements"] for d in hits.values())
        percent = 100.0 * covered / total if total else 100.0
        verdict = "ok" if percent >= floor else f"below {floor:.0f}%"
        print(f"coverage: {path} {percent:.1f}% of {total} statements ({verdict})")
        failed |= percent < floor
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
