"""A sweep's outputs from its episode records: Table 1 (markdown, CSV), plots and one HTML page.

Everything here is rendered from ``DIR/episodes.jsonl`` alone, so ``beltgrasp experiment report DIR``
can redo it at any time (also while a sweep is still running). ``report.html`` is self-contained:
plots are embedded as base64 data URIs, small videos too; larger videos are referenced by relative
paths inside ``DIR``, so the page opens from disk with no server.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import logging
import statistics
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from beltgrasp.experiments.metrics import (
    AVERAGE,
    CLUTTERS,
    EXECUTION_TITLES,
    OBJECT_FAMILIES,
    OBJECT_TITLES,
    PAPER_ABLATION_NOTE,
    CellRow,
    crashed_episodes,
    execution_of,
    executions_in,
    failure_counts,
    families_in,
    format_rate,
    latest_records,
    load_records,
    not_performed_causes,
    objects_of,
    paper_rate,
    speed_label,
    stage_times,
    table1_rows,
)
from beltgrasp.experiments.soak_summary import SOAK_FILE, soak_markdown

log = logging.getLogger(__name__)

EPISODES_FILE = "episodes.jsonl"
SWEEP_FILE = "sweep.json"
CSV_COLUMNS = (
    "execution",
    "pattern",
    "clutter",
    "speed_cm_s",
    "episodes",
    "targeted",
    "performed",
    "successes",
    "closed_on_target",
    "SR",
    "ER",
    "objects",
)
"""The columns of ``table1.csv``, in order (``objects``, the scenario family, last: older readers that
index the columns keep working)."""

MAX_EMBEDDED_VIDEO_BYTES = 3_000_000
"""Videos up to this size are embedded in report.html; larger ones are linked relatively."""


@dataclass(frozen=True)
class ReportFiles:
    """Paths of what :func:`render_report` wrote."""

    table_md: Path
    table_csv: Path
    sr_er_png: Path
    failures_png: Path
    stage_times_png: Path
    html: Path


def _speed_blocks(speeds: Sequence[float]) -> list[list[float]]:
    """Speeds two per table, like the paper's (5.5 and 11 side by side)."""
    s = sorted(speeds)
    return [s[i : i + 2] for i in range(0, len(s), 2)]


def _cell(ours: float | None, paper: float | None) -> str:
    return format_rate(ours) if paper is None else f"{format_rate(ours)} ({format_rate(paper)})"


def table1_markdown(rows: Sequence[CellRow], with_paper: bool = True) -> str:
    """Table 1 in the paper's layout, one table per execution (ours first): rows P SR / P ER, columns
    C1-C5 + Average per speed.

    Cells read "ours (paper)" when ``with_paper`` and the paper has the cell. Averages are the mean of
    the per-set rates. Clutter sets with no episodes show "–". Rows of both object families give one
    titled part per family, the built-in one first.
    """
    families = list(dict.fromkeys(r.objects for r in rows))
    if len(families) > 1:
        parts = []
        for f in families:
            parts += [f"## {OBJECT_TITLES.get(f, f)}", ""]
            parts.append(table1_markdown([r for r in rows if r.objects == f], with_paper))
        return "\n".join(parts)
    executions = list(dict.fromkeys(r.execution for r in rows))
    if len(executions) > 1:
        parts = []
        for e in executions:
            parts += [f"### {EXECUTION_TITLES.get(e, e)}", ""]
            parts.append(table1_markdown([r for r in rows if r.execution == e], with_paper))
        return "\n".join(parts)
    by = {(r.speed_cm_s, r.pattern, r.clutter): r for r in rows}
    speeds = sorted({r.speed_cm_s for r in rows})
    patterns = sorted({r.pattern for r in rows})
    out: list[str] = []
    for block in _speed_blocks(speeds):
        header = ["Pattern", "Metric"]
        for s in block:
            header += [f"{c} @{speed_label(s)}" for c in CLUTTERS] + [f"**Average @{speed_label(s)} cm/s**"]
        out.append("| " + " | ".join(header) + " |")
        out.append("|" + "|".join([":-:"] * len(header)) + "|")
        for p in patterns:
            for metric in ("SR", "ER"):
                cells = [p, metric]
                for s in block:
                    for c in (*CLUTTERS, AVERAGE):
                        row = by.get((s, p, c))
                        ours = None if row is None else (row.sr if metric == "SR" else row.er)
                        paper = paper_rate(s, p, metric, c) if with_paper else None
                        cells.append(_cell(ours, paper))
                out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def families_markdown(rows: Sequence[CellRow]) -> str:
    """The object families side by side: per execution, speed, pattern and metric, each family's
    average (the mean over its clutter sets), the difference in points and the paper's average.

    Empty when the rows hold one family only.
    """
    families = [f for f in OBJECT_FAMILIES if any(r.objects == f for r in rows)]
    if len(families) < 2:
        return ""
    avg = {(r.objects, r.execution, r.speed_cm_s, r.pattern): r for r in rows if r.clutter == AVERAGE}
    titles = {"builtin": "built-in", "real": "real scans"}
    header = ["Execution", "Speed (cm/s)", "Pattern", "Metric"]
    header += [titles.get(f, f) for f in families] + [f"{titles.get(families[1])} − built-in", "paper"]
    out = ["| " + " | ".join(header) + " |", "|" + "|".join([":-:"] * len(header)) + "|"]
    keys = sorted({(e, s, p) for _, e, s, p in avg}, key=lambda k: (k[0] != "closed", k[0], k[1], k[2]))
    for execution, speed, pattern in keys:
        for metric in ("SR", "ER"):
            values = []
            for f in families:
                row = avg.get((f, execution, speed, pattern))
                values.append(None if row is None else (row.sr if metric == "SR" else row.er))
            diff = (
                "–" if values[0] is None or values[1] is None else f"{100.0 * (values[1] - values[0]):+.0f}"
            )
            cells = [execution, speed_label(speed), pattern, metric, *(format_rate(v) for v in values)]
            cells += [diff, format_rate(paper_rate(speed, pattern, metric, AVERAGE))]
            out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def counts_markdown(rows: Sequence[CellRow]) -> str:
    """Per cell: episodes, targeted, performed (and of those closed on the target), successes,
    crashed, and pooled vs mean averages."""
    out = [
        "| Objects | Execution | Speed (cm/s) | Pattern | Clutter | Episodes | Targeted | Performed "
        "| Closed on target | Successes | Crashed | SR | ER | pooled SR | pooled ER |",
        "|" + "|".join([":-:"] * 15) + "|",
    ]
    for r in rows:
        c = r.counts
        out.append(
            f"| {r.objects} | {r.execution} | {speed_label(r.speed_cm_s)} | {r.pattern} | {r.clutter} | "
            f"{c.episodes} | "
            f"{c.targeted} | "
            f"{c.performed} | {c.closed_on_target} | {c.successes} | {c.crashed} | "
            f"{format_rate(r.sr)} | {format_rate(r.er)} | "
            f"{format_rate(r.pooled_sr)} | {format_rate(r.pooled_er)} |"
        )
    return "\n".join(out)


def write_table1_csv(rows: Sequence[CellRow], path: Path) -> Path:
    """``table1.csv``: one row per (pattern, clutter set or avg, speed); rates 0-1, empty if undefined.

    The ``avg`` row's counts are summed over the clutter sets; its SR and ER are the mean of the
    per-set rates (the paper's convention), not the ratio of those sums.
    """

    def rate(x: float | None) -> str:
        return "" if x is None else f"{x:.4f}"

    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            c = r.counts
            w.writerow(
                [
                    r.execution,
                    r.pattern,
                    r.clutter,
                    speed_label(r.speed_cm_s),
                    c.episodes,
                    c.targeted,
                    c.performed,
                    c.successes,
                    c.closed_on_target,
                    rate(r.sr),
                    rate(r.er),
                    r.objects,
                ]
            )
    return path


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _grouped_positions(n_groups: int, series: int, n_series: int, width: float) -> list[float]:
    """Bar positions of one series among ``n_series`` side by side around each group's index."""
    return [j + (series - (n_series - 1) / 2) * width for j in range(n_groups)]


def plot_sr_er(rows: Sequence[CellRow], path: Path) -> Path:
    """Bars of SR and ER (the per-set mean) per pattern and speed: each execution beside the paper's."""
    plt = _plt()
    series = list(dict.fromkeys((r.objects, r.execution) for r in rows))
    avg = {
        fe: {
            (r.pattern, r.speed_cm_s): r
            for r in rows
            if r.clutter == AVERAGE and (r.objects, r.execution) == fe
        }
        for fe in series
    }
    groups = sorted({k for by in avg.values() for k in by}, key=lambda k: (k[1], k[0]))
    labels = [f"{p}\n{speed_label(s)} cm/s" for p, s in groups]
    n_series = len(series) + 1
    w = 0.8 / n_series
    colours = {
        ("builtin", "closed"): "#1f77b4",
        ("builtin", "paper"): "#ff7f0e",
        ("real", "closed"): "#2ca02c",
        ("real", "paper"): "#d62728",
    }
    fig, axes = plt.subplots(1, 2, figsize=(max(6.0, 1.2 * len(groups) + 3), 3.8), sharey=True)
    for ax, metric in zip(axes, ("SR", "ER"), strict=True):
        for i, fe in enumerate(series):
            xs = _grouped_positions(len(groups), i, n_series, w)
            vals = [avg[fe].get(g) for g in groups]
            ours = [None if r is None else (r.sr if metric == "SR" else r.er) for r in vals]
            label = (
                f"ours (twin): {fe[1]}"
                if len(series) == len({e for _, e in series})
                else (f"ours (twin): {fe[0]}, {fe[1]}")
            )
            ax.bar(xs, [100 * (v or 0.0) for v in ours], w, label=label, color=colours.get(fe))
            for x, v in zip(xs, ours, strict=True):
                ax.text(x, 100 * (v or 0.0) + 1.5, format_rate(v), ha="center", fontsize=6)
        xs = _grouped_positions(len(groups), n_series - 1, n_series, w)
        paper = [paper_rate(s, p, metric, AVERAGE) for p, s in groups]
        ax.bar(xs, [100 * (v or 0.0) for v in paper], w, label="paper (real cell)", color="#bbbbbb")
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_ylim(0, 110)
        ax.set_title(f"{metric} (mean over clutter sets)")
        ax.set_ylabel("%")
        ax.grid(axis="y", alpha=0.3)
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, fontsize=8, loc="lower center", ncol=min(n_series, 3))
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    return _save(plt, fig, path)


def plot_soak(summary: dict[str, Any], path: Path) -> Path:
    """Per fault of a soak, what came of its attempts (stacked shares), with its episodes and crashes."""
    plt = _plt()
    faults = summary.get("faults", {})
    names = list(faults)
    classes = sorted({o for s in faults.values() for o in s["outcomes"]}, key=lambda o: (o != "success", o))
    fig, ax = plt.subplots(figsize=(9.0, 0.45 * len(names) + 1.4))
    left = [0.0] * len(names)
    others = ["#d62728", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
    for k, outcome in enumerate(classes):
        shares = []
        for n in names:
            total = sum(faults[n]["outcomes"].values()) or 1
            shares.append(100.0 * faults[n]["outcomes"].get(outcome, 0) / total)
        colour = "#2ca02c" if outcome == "success" else others[(k - 1) % len(others)]
        ax.barh(range(len(names)), shares, left=left, label=outcome.replace("_", " "), color=colour)
        left = [a + b for a, b in zip(left, shares, strict=True)]
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(
        [f"{n} ({faults[n]['episodes']} ep, {faults[n]['crashed']} crashed)" for n in names], fontsize=8
    )
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("% of attempts")
    ax.set_title("Soak: outcome of the attempts per injected fault")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return _save(plt, fig, path)


def plot_failures(failures: dict[float, Any], path: Path) -> Path:
    """Attempt outcomes per speed (grouped bars)."""
    plt = _plt()
    classes = sorted({k for c in failures.values() for k in c}, key=lambda k: (k != "success", k))
    speeds = sorted(failures)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(classes) + 2), 3.8))
    w = 0.8 / max(1, len(speeds))
    for i, s in enumerate(speeds):
        xs = _grouped_positions(len(classes), i, len(speeds), w)
        ax.bar(xs, [failures[s].get(k, 0) for k in classes], w, label=f"{speed_label(s)} cm/s")
    ax.set_xticks(range(len(classes)))
    ax.set_xticklabels(classes, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("attempts")
    ax.set_title("Attempt outcomes (crashed: per targeted object)")
    ax.grid(axis="y", alpha=0.3)
    if speeds:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(plt, fig, path)


def plot_stage_times(times: dict[float, Any], path: Path, top: int = 14) -> Path:
    """Median world seconds per stage and episode, per speed (horizontal bars, largest first)."""
    plt = _plt()
    speeds = sorted(times)
    order: dict[str, float] = {}
    for s in speeds:
        for st in times[s]:
            order[st.stage] = max(order.get(st.stage, 0.0), st.median_s)
    stages = sorted(order, key=lambda k: -order[k])[:top][::-1]
    fig, ax = plt.subplots(figsize=(7.5, max(3.0, 0.32 * len(stages) + 1.2)))
    h = 0.8 / max(1, len(speeds))
    for i, s in enumerate(speeds):
        med = {st.stage: st.median_s for st in times[s]}
        ys = _grouped_positions(len(stages), i, len(speeds), h)
        ax.barh(ys, [med.get(k, 0.0) for k in stages], h, label=f"{speed_label(s)} cm/s")
    ax.set_yticks(range(len(stages)))
    ax.set_yticklabels(stages, fontsize=8)
    ax.set_xlabel("world seconds per episode (median)")
    ax.set_title("Time per stage")
    ax.grid(axis="x", alpha=0.3)
    if speeds:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(plt, fig, path)


def _outcome_groups(records: Sequence[dict[str, Any]]) -> list[tuple[str, list[dict[str, Any]]]]:
    """The records per execution, and per object family when there are two, with their titles."""
    families = families_in(records)
    out = []
    for f in families:
        of_family = [r for r in records if objects_of(r) == f]
        for e in executions_in(of_family):
            title = EXECUTION_TITLES.get(e, e)
            if len(families) > 1:
                title = f"{OBJECT_TITLES.get(f, f)}: {title}"
            out.append((title, [r for r in of_family if execution_of(r) == e]))
    return out


def _failures_markdown(failures: dict[float, Any], what: str = "Outcome", by_count: bool = False) -> str:
    """Counts per class and speed; success first, then by name (or by the total, most first)."""
    total = Counter({k: 0 for c in failures.values() for k in c})
    for c in failures.values():
        total.update(c)
    classes = sorted(total, key=lambda k: (k != "success", -total[k] if by_count else 0, k))
    speeds = sorted(failures)
    out = [f"| {what} | " + " | ".join(f"{speed_label(s)} cm/s" for s in speeds) + " |"]
    out.append("|" + "|".join([":--"] + [":-:"] * len(speeds)) + "|")
    for k in classes:
        out.append(f"| {k} | " + " | ".join(str(failures[s].get(k, 0)) for s in speeds) + " |")
    return "\n".join(out)


def _stages_markdown(times: dict[float, Any]) -> str:
    out = [
        "| Speed (cm/s) | Stage | median s | mean s | max s | episodes with it |",
        "|:-:|:--|--:|--:|--:|--:|",
    ]
    for s in sorted(times):
        for st in times[s]:
            out.append(
                f"| {speed_label(s)} | {st.stage} | {st.median_s:.2f} | {st.mean_s:.2f} | {st.max_s:.2f} | "
                f"{st.episodes_with_stage} |"
            )
    return "\n".join(out)


def _sweep_summary(out_dir: Path) -> dict[str, Any]:
    path = out_dir / SWEEP_FILE
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        return {}
    return data if isinstance(data, dict) else {}


def _header_lines(records: Sequence[dict[str, Any]], sweep: dict[str, Any]) -> list[str]:
    prescreens = sorted({str(r.get("prescreen") or "offline") for r in records})
    wall = sum(float(run.get("wall_s", 0.0)) for run in sweep.get("runs", []))
    ep_wall = [float(r["wall_s"]) for r in records if isinstance(r.get("wall_s"), (int, float))]
    lines = [
        f"Episodes: {len(records)} ({sum(1 for r in records if r.get('crashed'))} crashed); "
        f"pre-screen: {', '.join(prescreens) or '–'}.",
    ]
    if sweep.get("runs"):
        lines.append(
            f"Sweep wall time: {wall / 60.0:.1f} min over {len(sweep['runs'])} run(s) "
            f"(workers: {', '.join(str(r.get('workers')) for r in sweep['runs'])})."
        )
    if ep_wall:
        lines.append(
            f"Episode wall time: median {statistics.median(ep_wall):.0f} s, "
            f"total {sum(ep_wall) / 60:.1f} min."
        )
    if "none" in prescreens:
        lines.append(f"Paper's ablation: {PAPER_ABLATION_NOTE}.")
    runs = sweep.get("runs") or []
    databases = runs[-1].get("databases") if runs and isinstance(runs[-1], dict) else None
    if isinstance(databases, dict) and databases:
        lines.append(
            "Databases: " + "; ".join(f"{f} objects against {d}" for f, d in databases.items()) + "."
        )
    skipped = runs[-1].get("skipped_reasons") if runs and isinstance(runs[-1], dict) else None
    if isinstance(skipped, dict) and skipped:
        reasons: dict[str, list[str]] = {}
        for where, reason in sorted(skipped.items()):
            reasons.setdefault(str(reason), []).append(str(where))
        for reason, where in reasons.items():
            lines.append(f"Skipped {', '.join(where)}: {reason}.")
    return lines


AVERAGE_NOTE = (
    "Cells read ours (paper). SR = successes / performed, ER = performed / targeted, by the paper's "
    "definitions: a grasp is performed when the gripper closes at a planned grasp, whatever it then "
    "holds; 'closed on target' (counts table) is how many of those closed on the planned object. "
    "Average = mean of the per-clutter-set rates over the sets run (the paper's convention, over C1-C5; "
    "the pooled rates of the summed counts are in the counts table). "
    "A crashed episode counts as targeted, nothing performed. "
    "'–' = undefined (nothing performed / no episodes). The paper's numbers are from the real cell "
    "(YCB database, GPT-4o pre-screen); ours from the MuJoCo twin."
)


def render_markdown(
    records: Sequence[dict[str, Any]], sweep: dict[str, Any], soak: dict[str, Any] | None = None
) -> str:
    """The whole ``table1.md`` (with a Faults section when ``soak``, a soak's summary, is given)."""
    rows = table1_rows(records)
    parts = ["# Table 1: SR and ER for grasping moving clutter", ""]
    parts += _header_lines(records, sweep)
    parts += [
        "",
        AVERAGE_NOTE,
        "",
        *(
            ["## Built-in and real scans side by side", "", families_markdown(rows), ""]
            if families_markdown(rows)
            else []
        ),
        table1_markdown(rows),
        "## Counts per cell",
        "",
        counts_markdown(rows),
        "",
    ]
    parts += ["## Attempt outcomes", ""]
    for title, mine in _outcome_groups(records):
        parts += [f"### {title}", "", _failures_markdown(failure_counts(mine)), ""]
        causes = not_performed_causes(mine)
        if any(causes.values()):
            parts += [
                NOT_PERFORMED_NOTE,
                "",
                _failures_markdown(causes, "Not performed: why", by_count=True),
                "",
            ]
    parts += ["## World seconds per stage and episode", "", _stages_markdown(stage_times(records)), ""]
    if soak is not None:
        parts += ["## Faults", "", SOAK_NOTE, "", soak_markdown(soak), ""]
    crashed = crashed_episodes(records)
    if crashed:
        parts += ["## Crashed episodes", ""]
        parts += [f"- `{c['key']}`: {c['error']}" for c in crashed]
        parts.append("")
    return "\n".join(parts)


def _md_table_to_html(md: str) -> str:
    """The pipe tables this module writes, as HTML (no markdown library needed)."""
    out: list[str] = []
    lines = [ln for ln in md.splitlines()]
    i = 0
    while i < len(lines):
        ln = lines[i]
        if (
            ln.startswith("|")
            and i + 1 < len(lines)
            and set(lines[i + 1].replace("|", "").strip()) <= set(":-")
        ):
            head = [c.strip() for c in ln.strip("|").split("|")]
            out.append(
                "<table><thead><tr>"
                + "".join(f"<th>{_inline(c)}</th>" for c in head)
                + "</tr></thead><tbody>"
            )
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip() for c in lines[i].strip("|").split("|")]
                out.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in cells) + "</tr>")
                i += 1
            out.append("</tbody></table>")
            continue
        if ln.strip():
            out.append(f"<p>{_inline(ln)}</p>")
        i += 1
    return "\n".join(out)


def _inline(text: str) -> str:
    t = html.escape(text)
    if t.startswith("**") and t.endswith("**"):
        t = f"<b>{t[2:-2]}</b>"
    return t


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _videos(out_dir: Path, limit: int) -> list[tuple[str, Path]]:
    found = sorted(out_dir.glob("episodes/*/*.mp4"))[:limit]
    return [(p.parent.name, p) for p in found]


_CSS = (
    "body{font-family:sans-serif;max-width:1300px;margin:1.5em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:0.6em 0;font-size:0.85em}"
    "td,th{border:1px solid #ccc;padding:3px 7px;text-align:center}th{background:#f2f2f2}"
    "img{max-width:100%;border:1px solid #eee}video{width:420px;margin:4px}"
    ".vid{display:inline-block;vertical-align:top;font-size:0.8em}pre{font-size:0.75em;white-space:pre-wrap}"
    ".side{display:flex;gap:1.5em;align-items:flex-start;overflow-x:auto}.side>div{flex:0 0 auto}"
)


NOT_PERFORMED_NOTE = (
    "The targets with no executed grasp, by why (ER's shortfall): passed over when every object left "
    "had no usable grasp or none feasible at any future state; otherwise the commonest end of "
    "Algorithm 1's future states for the target."
)

SOAK_NOTE = (
    "A soak: each episode had one fault injected (beltgrasp.experiments.faults). Per fault: its "
    "episodes, what came of their attempts, and what was injected."
)


def _soak_summary(out_dir: Path) -> dict[str, Any] | None:
    """The folder's ``soak.json``, or None (not a soak, or unreadable: the report goes on without it)."""
    path = out_dir / SOAK_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        log.warning("%s is unreadable (%s); the report has no Faults section", path, exc)
        return None
    return data if isinstance(data, dict) else None


def render_html(
    out_dir: Path,
    records: Sequence[dict[str, Any]],
    sweep: dict[str, Any],
    images: dict[str, Path],
    videos: int,
) -> str:
    """The self-contained ``report.html``."""
    rows = table1_rows(records)
    body = ["<h1>beltgrasp: Table 1 reproduced in simulation</h1>"]
    body += [f"<p>{html.escape(line)}</p>" for line in _header_lines(records, sweep)]
    body.append(f"<p><i>{html.escape(AVERAGE_NOTE)}</i></p>")
    side = families_markdown(rows)
    if side:
        body.append("<h2>Built-in objects and real scans side by side</h2>" + _md_table_to_html(side))
        body.append('<div class="side">')
        for f in [f for f in OBJECT_FAMILIES if any(r.objects == f for r in rows)]:
            family_rows = [r for r in rows if r.objects == f]
            body.append(
                f"<div><h3>{html.escape(OBJECT_TITLES.get(f, f))}</h3>"
                + _md_table_to_html(table1_markdown(family_rows))
                + "</div>"
            )
        body.append("</div>")
    else:
        body.append("<h2>Table 1</h2>" + _md_table_to_html(table1_markdown(rows)))
    body.append(f'<img alt="SR and ER" src="{_data_uri(images["sr_er"], "image/png")}">')
    body.append("<h2>Counts per cell</h2>" + _md_table_to_html(counts_markdown(rows)))
    body.append("<h2>Attempt outcomes</h2>")
    for title, mine in _outcome_groups(records):
        body.append(f"<h3>{html.escape(title)}</h3>")
        body.append(_md_table_to_html(_failures_markdown(failure_counts(mine))))
        causes = not_performed_causes(mine)
        if any(causes.values()):
            body.append(f"<p>{html.escape(NOT_PERFORMED_NOTE)}</p>")
            body.append(_md_table_to_html(_failures_markdown(causes, "Not performed: why", by_count=True)))
    body.append(f'<img alt="failure classes" src="{_data_uri(images["failures"], "image/png")}">')
    body.append("<h2>World seconds per stage</h2>")
    body.append(f'<img alt="stage times" src="{_data_uri(images["stage_times"], "image/png")}">')
    body.append(_md_table_to_html(_stages_markdown(stage_times(records))))
    soak = _soak_summary(out_dir)
    if soak is not None:
        body.append("<h2>Faults</h2>")
        body.append(f"<p>{html.escape(SOAK_NOTE)}</p>")
        body.append(_md_table_to_html(soak_markdown(soak)))
        if "faults" in images:
            body.append(f'<img alt="outcomes per fault" src="{_data_uri(images["faults"], "image/png")}">')
    crashed = crashed_episodes(records)
    if crashed:
        body.append("<h2>Crashed episodes</h2><ul>")
        body += [f"<li><code>{html.escape(c['key'])}</code>: {html.escape(c['error'])}</li>" for c in crashed]
        body.append("</ul>")
    vids = _videos(out_dir, videos)
    if vids:
        body.append("<h2>Episode videos</h2>")
        by_dir = {}
        for r in records:
            by_dir[Path(str(r.get("out_dir") or "")).name] = r
        for name, path in vids:
            if path.stat().st_size <= MAX_EMBEDDED_VIDEO_BYTES:
                src = _data_uri(path, "video/mp4")
            else:
                src = html.escape(path.relative_to(out_dir).as_posix())
            r = by_dir.get(name, {})
            outcomes = ", ".join(str(a.get("outcome")) for a in r.get("attempts") or [])
            body.append(
                f'<div class="vid"><video controls muted preload="metadata" src="{src}"></video>'
                f"<br>{html.escape(name)}: {html.escape(outcomes)}</div>"
            )
    return (
        '<!DOCTYPE html><html><head><meta charset="utf-8"><title>beltgrasp Table 1</title>'
        f"<style>{_CSS}</style></head><body>" + "\n".join(body) + "</body></html>\n"
    )


def render_report(
    out_dir: Path, records: Sequence[dict[str, Any]] | None = None, videos: int = 4
) -> ReportFiles:
    """Write table1.md, table1.csv, sr_er.png, failures.png, stage_times.png and report.html.

    Args:
        out_dir: the sweep directory.
        records: episode records; default: read ``out_dir/episodes.jsonl`` (last record per key).
        videos: how many episode videos the page shows.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recs = latest_records(records if records is not None else load_records(out_dir / EPISODES_FILE))
    sweep = _sweep_summary(out_dir)
    soak = _soak_summary(out_dir)
    rows = table1_rows(recs)
    files = ReportFiles(
        out_dir / "table1.md",
        out_dir / "table1.csv",
        out_dir / "sr_er.png",
        out_dir / "failures.png",
        out_dir / "stage_times.png",
        out_dir / "report.html",
    )
    files.table_md.write_text(render_markdown(recs, sweep, soak), encoding="utf-8")
    write_table1_csv(rows, files.table_csv)
    plot_sr_er(rows, files.sr_er_png)
    plot_failures(failure_counts(recs), files.failures_png)
    plot_stage_times(stage_times(recs), files.stage_times_png)
    images = {"sr_er": files.sr_er_png, "failures": files.failures_png, "stage_times": files.stage_times_png}
    if soak is not None and soak.get("faults"):
        images["faults"] = plot_soak(soak, out_dir / "faults.png")
    files.html.write_text(render_html(out_dir, recs, sweep, images, videos), encoding="utf-8")
    log.info("wrote %s, %s, plots and %s", files.table_md, files.table_csv, files.html)
    return files
