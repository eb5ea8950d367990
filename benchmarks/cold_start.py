"""Cold start: the matching time the world clock charges in a fresh process's first episode vs its second.

Issue 15: the first episode of a process charged 20.5 s of pre-screen compute to the world clock for
its first object (the YCB scans were read and their descriptors computed on demand) and missed the
clutter; the next process still charged 5.5 s. Episodes now prepare the database before their world
exists (:func:`beltgrasp.pipeline.prepare.prepare_database`), so the clock charges only per-object work.

Per database (the built-in one, and the YCB folder when it exists), each of ``--processes`` fresh
Python processes runs two episodes of the same scenario, seed and speed, one after the other: the same
observation and the same matching work twice, so the second episode's charge is the first's baseline.
The record is the ``matching`` stage the clock charged in each episode (``--time-measure process``,
CPU seconds of the process, numeric libraries on one thread as in a sweep's workers) and per object
the matcher's own wall seconds. The target: first / second <= 1.1.

Baseline, in the same run: the same processes with the preparation off
(``[episode] prepare_database = false``): models and their parts are loaded on demand, on the clock,
as before, so the cold start it saves is measured on the same machine under the same load. (The
baseline still reads the cache of loaded YCB geometry added with the preparation; before it, the
first object of every process also parsed the 58 OBJ files, about 19 s of CPU.) Variants alternate
per process. Before them, one process prepares each database, so every variant starts with the disk
caches warm (the "next process" case of the issue; ``--fresh-cache`` gives every process an empty
cache instead, the first run on a machine, which costs the YCB grasp planning in each).

    python benchmarks/cold_start.py --out /tmp/cold_start.json [--processes 3] [--scenario P3-C1-A1]
        [--ycb-root ../shared/ycb] [--no-ycb | --no-builtin] [--no-baseline] [--targets 1]
        [--fresh-cache]

Writes per database and variant: each process's first and second matching charge and their ratio,
the median and max ratio, and whether the median meets the target.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

log = logging.getLogger("bench.cold_start")

TARGET_RATIO = 1.1
ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


# --- the worker: two episodes in this (fresh) process ---------------------------------------------------


def run_worker(args: argparse.Namespace) -> dict[str, Any]:
    """Two episodes of one scenario in this process; their matching charges and per-object times."""
    t_import = time.perf_counter()
    from beltgrasp.experiments.episode import run_episode
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects import open_database

    database = open_database(args.database)
    settings = Settings().with_overrides(
        {
            "clock": {"time_measure": "process", "compute_time_scale": 1.0},
            "episode": {"record_video": False, "prepare_database": args.variant == "prepared"},
        }
    )
    out: dict[str, Any] = {"import_s": round(time.perf_counter() - t_import, 3), "episodes": []}
    for _ in range(2):
        t0, c0 = time.perf_counter(), time.process_time()
        ep = run_episode(args.scenario, args.speed_cm_s, database, None, args.targets, 0, settings)
        out["episodes"].append(
            {
                "matching_s": round(ep["stage_totals_s"].get("matching", 0.0), 4),
                "objects_wall_s": [m["seconds"].get("total") for m in ep["matches"]],
                "references": [m["reference"] for m in ep["matches"]],
                "database_prep": ep.get("database_prep"),
                "error": ep["error"],
                "wall_s": round(time.perf_counter() - t0, 2),
                "cpu_s": round(time.process_time() - c0, 2),
            }
        )
    return out


# --- the parent: fresh processes, variants, summary ----------------------------------------------------


def _env(cache_dir: str | None) -> dict[str, str]:
    env = dict(os.environ)
    env.update(dict.fromkeys(ONE_THREAD, "1"))
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    if cache_dir is not None:
        env["BELTGRASP_CACHE_DIR"] = cache_dir
    return env


def _fresh_process(
    args: argparse.Namespace, database: str, variant: str, cache: str | None
) -> dict[str, Any]:
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        "--database",
        database,
        "--variant",
        variant,
        "--scenario",
        args.scenario,
        "--speed-cm-s",
        str(args.speed_cm_s),
        "--targets",
        str(args.targets),
        "--out",
        "-",
    ]
    proc = subprocess.run(cmd, env=_env(cache), capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"worker failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _prepare(database: str, cache: str | None) -> None:
    """One process that prepares the database, so the variants start with the disk caches warm."""
    cmd = [sys.executable, "-m", "beltgrasp", "database", "prepare", "--database", database, "--json"]
    proc = subprocess.run(cmd, env=_env(cache), capture_output=True, text=True, check=False)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"prepare failed ({proc.returncode}):\n{proc.stderr[-3000:]}")


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    import numpy as np

    rows = []
    for r in runs:
        a, b = (e["matching_s"] for e in r["episodes"])
        rows.append({**r, "ratio": round(a / b, 3) if b > 0 else None})
    ratios = [row["ratio"] for row in rows if row["ratio"] is not None]
    first = [r["episodes"][0]["matching_s"] for r in rows]
    second = [r["episodes"][1]["matching_s"] for r in rows]
    return {
        "ratio_median": round(float(np.median(ratios)), 3) if ratios else None,
        "ratio_max": round(float(np.max(ratios)), 3) if ratios else None,
        "first_matching_s_median": round(float(np.median(first)), 3),
        "second_matching_s_median": round(float(np.median(second)), 3),
        "meets_target": bool(ratios) and float(np.median(ratios)) <= TARGET_RATIO,
        "runs": rows,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, help="JSON file ('-' prints it; the worker's channel)")
    p.add_argument("--processes", type=int, default=3, help="fresh processes per database and variant")
    p.add_argument("--scenario", default="P3-C1-A1", help="scenario of both episodes (default P3-C1-A1)")
    p.add_argument("--speed-cm-s", type=float, default=11.0)
    p.add_argument("--targets", type=int, default=1, help="objects to grasp per episode (default 1)")
    p.add_argument("--ycb-root", default=None, help="YCB folder (default: ../shared/ycb when found)")
    p.add_argument("--no-ycb", action="store_true", help="only the built-in database")
    p.add_argument("--no-builtin", action="store_true", help="only the YCB database")
    p.add_argument("--no-baseline", action="store_true", help="skip the variant without preparation")
    p.add_argument("--fresh-cache", action="store_true", help="an empty disk cache for every process")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--database", default="builtin", help=argparse.SUPPRESS)
    p.add_argument("--variant", default="prepared", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.worker:
        logging.getLogger("beltgrasp").setLevel(logging.ERROR)
        print(json.dumps(run_worker(args)))
        return 0

    from beltgrasp.objects.ycb import find_ycb_root

    databases = {} if args.no_builtin else {"builtin": "builtin"}
    ycb = args.ycb_root or (None if args.no_ycb else find_ycb_root())
    if ycb is not None and not args.no_ycb:
        databases["ycb"] = str(ycb)
    variants = ["prepared"] if args.no_baseline else ["prepared", "unprepared"]
    result: dict[str, Any] = {
        "benchmark": "cold_start",
        "what": "matching charged by the world clock (process CPU s) in the first vs the second episode "
        "of a fresh process, same scenario and seed; 'unprepared' is the behaviour before issue 15",
        "scenario": args.scenario,
        "speed_cm_s": args.speed_cm_s,
        "targets": args.targets,
        "time_measure": "process",
        "target_ratio": TARGET_RATIO,
        "disk_cache": "fresh per process" if args.fresh_cache else "warm (prepared once before)",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "databases": {},
    }
    for name, spec in databases.items():
        if not args.fresh_cache:
            log.info("%s: preparing the disk caches once", name)
            _prepare(spec, None)
        runs: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
        for k in range(args.processes):
            for variant in variants if k % 2 == 0 else variants[::-1]:
                with tempfile.TemporaryDirectory(prefix="cold_start_cache_") as tmp:
                    run = _fresh_process(args, spec, variant, tmp if args.fresh_cache else None)
                runs[variant].append(run)
                first, second = (e["matching_s"] for e in run["episodes"])
                log.info(
                    "%s %-10s process %d: matching %.2f s then %.2f s (%s)",
                    name,
                    variant,
                    k,
                    first,
                    second,
                    run["episodes"][0]["error"] or "ok",
                )
        result["databases"][name] = {"spec": spec, **{v: _summary(r) for v, r in runs.items()}}
        result["machine"]["load_avg"] = os.getloadavg()
        text = json.dumps(result, indent=2)
        if args.out != "-":
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(text)
    for name, rec in result["databases"].items():
        for v in variants:
            log.info(
                "%s %-10s first/second median %.3f (max %.3f; target %.1f)",
                name,
                v,
                rec[v]["ratio_median"],
                rec[v]["ratio_max"],
                TARGET_RATIO,
            )
    if args.out == "-":
        print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
