"""``beltgrasp match``: one global observation, segmentation, clouds, pre-screen, registration.

Builds the simulated cell with a scenario's objects, moves the wrist camera to the global (diagonal)
observation pose, captures one frame and matches every detected object to the database. Writes
``DIR/match.json`` (key ``objects``: per object its category, ``S_c``, candidates, reference, ``S_f``,
two-sided score and seconds per step) and ``DIR/match.png`` (the frame with each registered reference
ray-cast at its pose as a coloured overlay, and the detection outlines).

Scenarios: ``demo`` is a dense row of novel objects (generated so that they are not in the database)
at the belt's start. When ``beltgrasp.objects.scenarios`` provides ``load_scenario(id, database)``,
every id it knows is accepted too.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.matching.matcher import MatchConfig, MatchResult, match_objects
from beltgrasp.matching.prescreen import PRESCREEN_KINDS, PrescreenConfig, make_prescreener
from beltgrasp.objects.database import ObjectDatabase, open_database
from beltgrasp.perception.clouds import raycast_depth
from beltgrasp.perception.segmentation import (
    Detection,
)

logger = logging.getLogger(__name__)

DEMO_CATEGORIES = ("can", "box", "bottle", "cup", "fruit")


def add_match_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``match`` on an ``argparse`` sub-parser collection; its ``func`` runs it."""
    sp = subparsers.add_parser("match", help="global detection and similarity matching on one frame")
    sp.add_argument(
        "--scenario", default="demo", help="scenario id ('demo': novel objects at the belt start)"
    )
    sp.add_argument(
        "--prescreen", choices=PRESCREEN_KINDS, default="offline", help="pre-screener (default offline)"
    )
    sp.add_argument("--database", default="builtin", help="object database: 'builtin' or a YCB folder")
    sp.add_argument("--k", type=int, default=None, help="candidates per object (default from MatchConfig)")
    sp.add_argument("--llm-url", default=None, help="chat-completions base URL for --prescreen llm")
    sp.add_argument("--llm-model", default=None, help="model name for --prescreen llm")
    sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sp.add_argument("--out", required=True, help="output directory")
    sp.set_defaults(func=cmd_match)
    return sp


def cmd_match(args: argparse.Namespace) -> int:
    """The ``match`` command's function (returns the exit code)."""
    from dataclasses import replace

    database = open_database(args.database)
    pcfg = PrescreenConfig()
    llm = pcfg.llm
    if getattr(args, "llm_url", None):
        llm = replace(llm, url=args.llm_url)
    if getattr(args, "llm_model", None):
        llm = replace(llm, model=args.llm_model)
    pcfg = replace(pcfg, llm=llm)
    mcfg = MatchConfig() if args.k is None else MatchConfig(k=args.k)
    result = run_match(Path(args.out), args.scenario, database, args.prescreen, pcfg, mcfg, args.seed)
    for o in result["objects"]:
        logger.info(
            "%-8s S_c %.2f -> %-24s S_f %.2f score %.2f %s",
            o["category"],
            o["S_c"],
            o["reference"],
            o["S_f"],
            o["score"],
            o.get("error") or "",
        )
    logger.info("wrote %s and %s", Path(args.out) / "match.json", Path(args.out) / "match.png")
    return 0


def scenario_objects(scenario: str, database: ObjectDatabase, seed: int) -> list[Any]:
    """The placed objects of a scenario id (``demo`` or one the scenarios module knows).

    Raises:
        InputDataError: unknown scenario id.
    """
    from beltgrasp.world.config import WorkcellConfig

    if scenario == "demo":
        from beltgrasp.experiments.scene import demo_clutter
        from beltgrasp.objects.novel import generate_novel

        rng = np.random.default_rng(seed)
        models = [generate_novel(c, rng, database) for c in DEMO_CATEGORIES]
        return demo_clutter(models, WorkcellConfig().belt, rng)
    try:
        scenarios = importlib.import_module("beltgrasp.objects.scenarios")
    except ImportError:
        scenarios = None
    loader = getattr(scenarios, "load_scenario", None) if scenarios is not None else None
    if loader is None:
        raise InputDataError(f"unknown scenario '{scenario}': only 'demo' is available until scenarios exist")
    placed = loader(scenario, database)
    return list(getattr(placed, "objects", placed))


def run_match(
    out_dir: Path,
    scenario: str,
    database: ObjectDatabase,
    prescreen: str = "offline",
    prescreen_config: PrescreenConfig | None = None,
    config: MatchConfig | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Build the cell, observe once, match, write ``match.json`` and ``match.png``; returns the JSON."""
    from beltgrasp.experiments.scene import observe_global_view
    from beltgrasp.world.config import WorkcellConfig
    from beltgrasp.world.sim import SimWorld

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config = config or MatchConfig()
    placed = scenario_objects(scenario, database, seed)
    cell = WorkcellConfig()
    with SimWorld(cell, placed) as world:
        frame, detections, segmentation_s = observe_global_view(world)
        seconds_seg = {"segmentation": segmentation_s}
        prescreener = make_prescreener(prescreen, database, prescreen_config)
        results = match_objects(frame, detections, database, prescreener, config)
        objects = []
        for det, r in zip(detections, results, strict=True):
            rec = r.to_json()
            rec["seconds"] = {**{k: round(v, 4) for k, v in seconds_seg.items()}, **rec["seconds"]}  # type: ignore[dict-item]
            if det.instance_index is not None:
                truth = world.placed_objects[det.instance_index]
                rec["true_model"] = truth.model.model_id
                # Nothing has stepped the simulation since the frame was taken.
                rec["true_position_m"] = np.round(world.object_pose(det.instance_index)[:3, 3], 5).tolist()
            objects.append(rec)
        out = {
            "scenario": scenario,
            "prescreen": prescreen,
            "database": database.name,
            "k": config.k,
            "n_placed": len(placed),
            "n_detected": len(detections),
            "objects": objects,
            "T_world_camera": np.round(frame.T_world_camera, 6).tolist(),
        }
    (out_dir / "match.json").write_text(json.dumps(out, indent=2))
    write_overlay(out_dir / "match.png", frame, detections, results, database)
    return out


_COLOURS = np.array(
    [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
    ],
    dtype=float,
)


def overlay_image(
    frame: RGBDFrame, detections: list[Detection], results: list[MatchResult], database: ObjectDatabase
) -> NDArray[np.uint8]:
    """The frame's RGB with each reference model ray-cast at its pose (tinted) and detection outlines."""
    import cv2

    img = frame.rgb.astype(float).copy()
    h, w = img.shape[:2]
    for i, (det, r) in enumerate(zip(detections, results, strict=True)):
        colour = _COLOURS[i % len(_COLOURS)]
        if r.reference is not None and r.T_world_model is not None:
            T_world_scaled = r.T_world_model @ np.diag([r.scale, r.scale, r.scale, 1.0])
            render = raycast_depth(
                database.get(r.reference).mesh, T_world_scaled, frame.intrinsics, frame.T_world_camera
            )
            if render is not None:
                hit = render.full_image((h, w)) > 0.0
                img[hit] = 0.45 * img[hit] + 0.55 * colour
        out = img.astype(np.uint8)
        contours, _ = cv2.findContours(det.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, tuple(int(c) for c in colour), 1)
        size = f" x{r.scale:.2f}" if r.scale != 1.0 else ""
        label = f"{det.category}: {r.reference or 'FAILED'}{size} S_f {r.fitness:.2f} F {r.score:.2f}"
        u0, v0 = det.bbox[0], max(det.bbox[1] - 4, 10)
        cv2.putText(out, label, (u0, v0), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 2, cv2.LINE_AA)
        cv2.putText(
            out,
            label,
            (u0, v0),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            tuple(int(c) for c in colour),
            1,
            cv2.LINE_AA,
        )
        img = out.astype(float)
    return img.astype(np.uint8)


def write_overlay(
    path: Path,
    frame: RGBDFrame,
    detections: list[Detection],
    results: list[MatchResult],
    database: ObjectDatabase,
) -> None:
    """Write :func:`overlay_image` as a PNG."""
    import imageio.v3 as iio

    iio.imwrite(path, overlay_image(frame, detections, results, database))
