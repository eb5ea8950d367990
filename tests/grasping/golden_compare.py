"""Golden data for the grasping tests: read, rewrite, and compare with explicit tolerances.

Set ``BELTGRASP_UPDATE_GOLDEN=1`` to rewrite the files from the code as it is (then review the diff
with ``git diff tests/data`` and commit it with the change that explains it).

Some results are chaotic across CPUs: Open3D's FPFH features differ in their last bits between vector
units, and a near tie in RANSAC then picks another reference (measured: P1-C1-A1 recorded on the
project's first machine picks 061_foam_brick, an AMD EPYC without AVX-512 picks 016_pear, scores
0.8297 and 0.8304). A case may therefore keep one variant per kind of machine, ``NAME@TAG.json``
beside ``NAME.json``, written with ``BELTGRASP_UPDATE_GOLDEN=variant`` on that machine; the check
passes when the output matches any recorded variant, so a code change still fails on every machine.
Rewriting with ``=1`` deletes the variants (they must be recorded again where they came from).

The AVX2 variants can be recorded on an AVX-512 machine: the difference comes from OpenBLAS's kernels,
which ``OPENBLAS_CORETYPE=Haswell`` selects (measured at a30190c: with it, P1-C1-A1 and P2-C3-A3 came
out byte for byte as their ``@x86_64-AuthenticAMD-avx2`` files). So a variant can be rewritten here:
run with ``=1`` under it and save the file as the variant, then rewrite the main file without it.
"""

from __future__ import annotations

import json
import math
import os
import platform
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


def machine_tag() -> str:
    """The kind of CPU, as far as floating-point results go: architecture, vendor, widest vector unit."""
    vendor, isa = "", "base"
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        if line.startswith("vendor_id") and not vendor:
            vendor = line.split(":", 1)[1].strip()
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            isa = "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "base"
            break
    return "-".join(x for x in (platform.machine(), vendor, isa) if x)


def _variants(path: Path) -> list[Path]:
    return sorted(path.parent.glob(f"{path.stem}@*{path.suffix}"))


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
        text = json.dumps(actual, indent=1, sort_keys=True) + "\n"
        if os.environ[UPDATE_ENV] == "variant":
            target = path.with_name(f"{path.stem}@{machine_tag()}{path.suffix}")
        else:
            target = path
            for stale in _variants(path):
                stale.unlink()
        target.write_text(text)
        pytest.skip(f"rewrote {target} ({UPDATE_ENV} is set)")
    if not path.is_file():
        pytest.fail(f"golden file {path} is missing; create it with {UPDATE_ENV}=1")
    # Through JSON, so tuples and lists compare alike.
    got = json.loads(json.dumps(actual))
    tried = []
    for candidate in (path, *_variants(path)):
        diffs = diff_values(json.loads(candidate.read_text()), got, tolerances)
        if not diffs:
            return
        tried.append((len(diffs), candidate.name, diffs))
    n, nearest, diffs = min(tried)
    shown = "\n  ".join(diffs[:MAX_LINES])
    more = f"\n  ... and {n - MAX_LINES} more" if n > MAX_LINES else ""
    pytest.fail(
        f"{name}: matches none of {len(tried)} recorded variant(s); nearest {nearest}, where {n} values "
        f"differ (expected -> actual):\n  {shown}{more}\n"
        f"If the change is intended, rewrite the file with {UPDATE_ENV}=1 and commit the diff; if only "
        f"this machine ({machine_tag()}) differs, add its variant with {UPDATE_ENV}=variant.",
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
