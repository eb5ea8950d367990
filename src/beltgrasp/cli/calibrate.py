"""The ``calibrate`` commands: ``hand-eye`` (the wrist camera's mount), ``belt`` (its plane, direction),
``ur-kinematics`` (the arm's factory DH calibration, read from its controller's file)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from beltgrasp.cli.common import cell_settings, config_arg, positive_int

log = logging.getLogger("beltgrasp")


def _point(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: write X,Y,Z in metres, e.g. 0.05,0.45,0.002") from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: three numbers X,Y,Z")
    return values[0], values[1], values[2]


def _cmd_hand_eye(args: argparse.Namespace) -> int:
    import numpy as np

    from beltgrasp.calibration.hand_eye import HandEyeConfig
    from beltgrasp.experiments.calibrate import run_hand_eye

    settings, cell = cell_settings(args, may_be_new=True)
    board_at = None if args.board_at is None else np.asarray(args.board_at)
    record = run_hand_eye(
        settings, args.world, Path(args.out), cell, board_at, config=HandEyeConfig(views=args.views)
    )
    log.info(
        "T_flange_camera xyz %s m, rotvec %s rad, from %d views; residual %.2f mm, %.3f°; "
        "reprojection %.2f px",
        [round(v, 4) for v in record["T_flange_camera"]["xyz_m"]],
        [round(v, 4) for v in record["T_flange_camera"]["rotvec_rad"]],
        record["views_used"],
        record["residual_position_mm"],
        record["residual_angle_deg"],
        record["reprojection_px"],
    )
    if "error_vs_twin_mm" in record:
        log.info(
            "against the twin's mount: %.3f mm, %.4f°",
            record["error_vs_twin_mm"],
            record["error_vs_twin_deg"],
        )
    log.info(
        "wrote calibration.json, hand_eye_view.png in %s%s", args.out, f"; updated {cell}" if cell else ""
    )
    return 0


def _cmd_belt(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.calibrate import run_belt

    settings, cell = cell_settings(args, may_be_new=True)

    def ask() -> None:
        input("Lay the ChArUco board flat on the running belt, upstream of the camera, then press Enter: ")

    record = run_belt(
        settings, args.world, Path(args.out), cell, place_board=ask if args.world == "real" else None
    )
    log.info(
        "belt top %.4f m (plane RMS %.2f mm), tilt %.3f°, heading %.3f°, "
        "measured speed %.4f m/s (commanded %.4f)",
        record["top_z_m"],
        record["plane_rms_mm"],
        record["tilt_deg"],
        record["heading_deg"],
        record["measured_speed_m_s"],
        record["commanded_speed_m_s"],
    )
    log.info("wrote calibration.json, belt_view.png in %s%s", args.out, f"; updated {cell}" if cell else "")
    return 0


def _cmd_ur_kinematics(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.calibrate import run_ur_kinematics

    record = run_ur_kinematics(args.conf, Path(args.out), args.cell)
    shift = record["flange_shift_vs_nominal_mm"]
    log.info(
        "read the DH corrections of %s: they move the flange %.2f mm from the nominal UR5e (median; "
        "max %.2f mm over 500 configurations)",
        args.conf,
        shift["median"],
        shift["max"],
    )
    log.info("wrote calibration.json in %s%s", args.out, f"; updated {args.cell}" if args.cell else "")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cal = sub.add_parser(
        "calibrate", help="calibrate the cell: hand-eye, belt, ur-kinematics"
    ).add_subparsers(dest="calibration", required=True)
    for name, func, text in (
        ("hand-eye", _cmd_hand_eye, "the wrist camera's pose on the flange, from views of a ChArUco board"),
        (
            "belt",
            _cmd_belt,
            "the belt's plane and direction (the world frame), from depth and a board it carries",
        ),
    ):
        sp = cal.add_parser(name, help=text)
        sp.add_argument(
            "--world", choices=("sim", "real"), default="sim", help="sim (the twin, default) or real"
        )
        sp.add_argument("--cell", type=Path, default=None, help="the cell's TOML to write the result into")
        sp.add_argument("--out", default=f"out/calibrate-{name}", help="output directory")
        config_arg(sp)
        if name == "hand-eye":
            sp.add_argument("--views", type=positive_int, default=12, help="arm poses to visit (default 12)")
            sp.add_argument(
                "--board-at",
                type=_point,
                default=None,
                help="X,Y,Z of the board's centre (world, m); real cell",
            )
        sp.set_defaults(func=func)
    sp = cal.add_parser(
        "ur-kinematics", help="the arm's factory DH calibration, from its controller's calibration.conf"
    )
    sp.add_argument(
        "--from",
        dest="conf",
        type=Path,
        required=True,
        help="the controller's calibration.conf (its [mounting] section holds the corrections)",
    )
    sp.add_argument("--cell", type=Path, default=None, help="the cell's TOML to write the result into")
    sp.add_argument("--out", default="out/calibrate-ur-kinematics", help="output directory")
    sp.set_defaults(func=_cmd_ur_kinematics)
