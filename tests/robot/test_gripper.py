"""Tests for beltgrasp.robot.gripper: collision boxes and the closing region in the TCP frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.robot.gripper import (
    GRIPPER_PRESETS,
    ROBOTIQ_2F85,
    ROBOTIQ_2F140,
    Box,
    GripperSpec,
    gripper_preset,
)

ATOL = 1e-12
PRESETS = [ROBOTIQ_2F140, ROBOTIQ_2F85]


def by_name(boxes: list[Box]) -> dict[str, Box]:
    return {b.name: b for b in boxes}


def centre(box: Box) -> np.ndarray:
    return box.T_parent_box[:3, 3]


def z_span(box: Box) -> tuple[float, float]:
    return centre(box)[2] - box.half_extents_m[2], centre(box)[2] + box.half_extents_m[2]


def widths(g: GripperSpec) -> list[float]:
    return [0.0, 0.01, g.stroke_m / 2.0, g.stroke_m]


@pytest.mark.parametrize("g", PRESETS, ids=lambda g: g.name)
def test_pads_inner_faces_are_width_apart_and_tcp_at_their_centre(g: GripperSpec) -> None:
    for w in widths(g):
        boxes = by_name(g.collision_boxes(w))
        assert set(boxes) == {"palm", "finger0", "finger1", "pad0", "pad1"}
        pad0, pad1 = boxes["pad0"], boxes["pad1"]
        inner0 = centre(pad0)[1] - pad0.half_extents_m[1]  # finger 0 is on +y
        inner1 = centre(pad1)[1] + pad1.half_extents_m[1]
        assert inner0 - inner1 == pytest.approx(w, abs=ATOL)
        assert inner0 == pytest.approx(w / 2.0, abs=ATOL)
        # TCP (the origin) is the centre of the pads.
        np.testing.assert_allclose((centre(pad0) + centre(pad1)) / 2.0, 0.0, atol=ATOL)
        np.testing.assert_allclose(pad0.half_extents_m, pad1.half_extents_m, atol=0)
        assert pad0.half_extents_m[2] * 2.0 == pytest.approx(g.pad_length_m, abs=ATOL)
        assert pad0.half_extents_m[1] * 2.0 == pytest.approx(g.pad_thickness_m, abs=ATOL)
        for box in boxes.values():
            np.testing.assert_array_equal(box.T_parent_box[:3, :3], np.eye(3))


@pytest.mark.parametrize("g", PRESETS, ids=lambda g: g.name)
def test_boxes_stack_from_flange_to_fingertips(g: GripperSpec) -> None:
    boxes = by_name(g.collision_boxes(g.stroke_m / 3.0))
    palm = boxes["palm"]
    # The palm spans from the flange to the finger roots.
    assert z_span(palm)[0] == pytest.approx(-g.flange_to_tcp_m, abs=ATOL)
    assert z_span(palm)[1] == pytest.approx(g.palm_end_z_m, abs=ATOL)
    np.testing.assert_allclose(palm.half_extents_m * 2.0, g.palm_size_m, atol=ATOL)
    for i, side in enumerate((1.0, -1.0)):
        finger, pad = boxes[f"finger{i}"], boxes[f"pad{i}"]
        assert z_span(finger) == pytest.approx((g.palm_end_z_m, g.fingertip_z_m), abs=ATOL)
        assert z_span(pad)[1] == pytest.approx(g.fingertip_z_m, abs=ATOL)  # pads end at the tip
        # The finger sits right behind its pad, on the same side.
        pad_outer = centre(pad)[1] + side * pad.half_extents_m[1]
        finger_inner = centre(finger)[1] - side * finger.half_extents_m[1]
        assert finger_inner == pytest.approx(pad_outer, abs=ATOL)
        assert np.sign(centre(finger)[1]) == side
    assert g.fingertip_z_m - g.palm_end_z_m == pytest.approx(g.finger_length_m, abs=ATOL)


@pytest.mark.parametrize(
    ("g", "flange_to_tcp_m"), [(ROBOTIQ_2F140, 0.1975), (ROBOTIQ_2F85, 0.1575)], ids=["2f140", "2f85"]
)
def test_tcp_offset_of_presets(g: GripperSpec, flange_to_tcp_m: float) -> None:
    assert g.flange_to_tcp_m == pytest.approx(flange_to_tcp_m, abs=ATOL)
    T = g.T_flange_tcp
    np.testing.assert_array_equal(T[:3, :3], np.eye(3))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, flange_to_tcp_m], atol=ATOL)
    assert g.tcp_from_palm_end_m == pytest.approx(g.finger_length_m - g.pad_length_m / 2.0, abs=ATOL)


@pytest.mark.parametrize("g", PRESETS, ids=lambda g: g.name)
def test_width_is_clamped_to_the_stroke(g: GripperSpec) -> None:
    assert g.clamp_width(-0.02) == 0.0
    assert g.clamp_width(g.stroke_m + 0.05) == g.stroke_m
    for asked, expected in [(g.stroke_m + 0.05, g.stroke_m), (-0.02, 0.0)]:
        pads = by_name(g.collision_boxes(asked))
        gap = (centre(pads["pad0"])[1] - pads["pad0"].half_extents_m[1]) - (
            centre(pads["pad1"])[1] + pads["pad1"].half_extents_m[1]
        )
        assert gap == pytest.approx(expected, abs=ATOL)
        assert g.closing_region(asked).half_extents_m[1] * 2.0 == pytest.approx(expected, abs=ATOL)


@pytest.mark.parametrize("g", PRESETS, ids=lambda g: g.name)
def test_closing_region_is_the_gap_between_the_pads(g: GripperSpec) -> None:
    for w in widths(g):
        region = g.closing_region(w)
        assert region.name == "closing_region"
        np.testing.assert_allclose(centre(region), 0.0, atol=ATOL)  # centred on the TCP
        np.testing.assert_allclose(
            region.half_extents_m, [g.finger_width_m / 2.0, w / 2.0, g.pad_length_m / 2.0], atol=ATOL
        )
        pads = by_name(g.collision_boxes(w))
        # Same z and x extent as the pads; its y faces are the pads' inner faces.
        assert z_span(region) == pytest.approx(z_span(pads["pad0"]), abs=ATOL)
        assert region.half_extents_m[0] == pytest.approx(pads["pad0"].half_extents_m[0], abs=ATOL)
        assert centre(region)[1] + region.half_extents_m[1] == pytest.approx(
            centre(pads["pad0"])[1] - pads["pad0"].half_extents_m[1], abs=ATOL
        )


def test_fits() -> None:
    g = ROBOTIQ_2F140
    assert g.fits(0.10)
    assert g.fits(0.14)
    assert not g.fits(0.141)
    assert not g.fits(0.13, clearance_m=0.02)
    assert g.fits(0.12, clearance_m=0.02)


def test_presets_and_lookup() -> None:
    assert GRIPPER_PRESETS == {"robotiq_2f140": ROBOTIQ_2F140, "robotiq_2f85": ROBOTIQ_2F85}
    assert gripper_preset("robotiq_2f85") is ROBOTIQ_2F85
    assert ROBOTIQ_2F140.stroke_m == 0.140 and ROBOTIQ_2F85.stroke_m == 0.085
    with pytest.raises(ConfigError, match="robotiq_2f140, robotiq_2f85"):
        gripper_preset("robotiq_2f14")


def test_spec_validation() -> None:
    with pytest.raises(ValueError, match="stroke_m"):
        dataclasses.replace(ROBOTIQ_2F140, stroke_m=0.0)
    with pytest.raises(ValueError, match="pad_length_m"):
        dataclasses.replace(ROBOTIQ_2F140, pad_length_m=0.2)
