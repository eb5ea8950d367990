"""Golden data for the grasping tests: read, rewrite, and compare with explicit tolerances.

Set ``BELTGRASP_UPDATE_GOLDEN=1`` to rewrite the files from the code as it is (then review the diff
with ``git diff tests/data`` and commit it with the change that explains it).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "data" / "golden_plans"
UPDATE_ENV = "BELTGRASP_UPDATE_GOLDEN"
MAX_LINES = 40


def updating() -> bool:
    """Whether the golden files are to be rewritten instead of compared."""
    return os.environ.get(UPDATE_ENV, "") not in ("", "0")


def check_golden(name: str, actual: dict[str, Any], tolerances: Mapping[str, float]) -> None:
    """Compare ``actual`` with ``GOLDEN_DIR/name`` (or rewrite it); fail with every difference listed.

    Args:
        name: file name under :data:`GOLDEN_DIR`.
        actual: the JSON-able values the code produces now.
        tolerances: absolute tolerance per key name (the last path component); keys not listed
            compare exactly, and so do strings, integers and booleans.
    """
    path = GOLDEN_DIR / name
    if updating():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(actual, indent=1, sort_keys=True) + "\n")
        pytest.skip(f"rewrote {path} ({UPDATE_ENV} is set)")
    if not path.is_file():
        pytest.fail(f"golden file {path} is missing; create it with {UPDATE_ENV}=1")
    expected = json.loads(path.read_text())
    # Through JSON, so tuples and lists compare alike.
    diffs = diff_values(expected, json.loads(json.dumps(actual)), tolerances)
    if diffs:
        shown = "\n  ".join(diffs[:MAX_LINES])
        more = f"\n  ... and {len(diffs) - MAX_LINES} more" if len(diffs) > MAX_LINES else ""
        pytest.fail(
            f"{name}: {len(diffs)} values differ from the golden data (expected -> actual):\n"
            f"  {shown}{more}\n"
            f"If the change is intended, rewrite the file with {UPDATE_ENV}=1 and commit the diff.",
            pytrace=False,
        )


def diff_values(expected: Any, actual: Any, tolerances: Mapping[str, float], path: str = "") -> list[str]:
    """Every difference between two JSON values, one line each (path: expected -> actual)."""
    key = path.rsplit(".", 1)[-1].split("[", 1)[0]
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = []
        for k in sorted(set(expected) | set(actual)):
            p = f"{path}.{k}" if path else k
            if k not in actual:
                out.append(f"{p}: missing (expected {_short(expected[k])})")
            elif k not in expected:
                out.append(f"{p}: unexpected {_short(actual[k])}")
            else:
                out.extend(diff_values(expected[k], actual[k], tolerances, p))
        return out
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return [f"{path}: length {len(expected)} -> {len(actual)}"]
        out = []
        for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
            out.extend(diff_values(e, a, tolerances, f"{path}[{i}]"))
        return out
    numeric = (int, float)
    if (
        isinstance(expected, numeric)
        and isinstance(actual, numeric)
        and not isinstance(expected, bool)
        and not isinstance(actual, bool)
        and (isinstance(expected, float) or isinstance(actual, float))
    ):
        tol = tolerances.get(key, 0.0)
        if math.isnan(expected) and math.isnan(actual):
            return []
        if abs(expected - actual) <= tol:
            return []
        return [f"{path}: {expected!r} -> {actual!r} (|Δ| {abs(expected - actual):.3g} > tol {tol:g})"]
    if expected != actual or type(expected) is not type(actual):
        return [f"{path}: {_short(expected)} -> {_short(actual)}"]
    return []


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 80 else text[:77] + "..."
