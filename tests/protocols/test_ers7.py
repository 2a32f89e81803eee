"""The body model against the reference facts (ers7.ini, ERS7Info.h, Sony model information)."""

import math

import pytest

from protocols import ers7
from protocols.errors import UnknownName

# ers7.ini ranges in degrees, as printed in aibo-remote-interfaces.md §1.4.
INI_RANGES = {
    "legLF1": (-120, 134), "legLF2": (-9, 91), "legLF3": (-29, 119),
    "legLH1": (-120, 134), "legLH2": (-9, 91), "legLH3": (-29, 119),
    "legRH1": (-134, 120), "legRH2": (-9, 91), "legRH3": (-29, 119),
    "legRF1": (-134, 120), "legRF2": (-9, 91), "legRF3": (-29, 119),
    "neck": (-79, 2), "headPan": (-91, 91), "headTilt": (-16, 44),
    "tailPan": (-59, 59), "tailTilt": (2, 63), "mouth": (-58, -3),
    "earL": (0, 1), "earR": (0, 1),
}  # fmt: skip

LOCATORS = {
    "legLF1": "PRM:/r2/c1-Joint2:21", "legLF2": "PRM:/r2/c1/c2-Joint2:22",
    "legLF3": "PRM:/r2/c1/c2/c3-Joint2:23", "legLH1": "PRM:/r3/c1-Joint2:31",
    "legRH1": "PRM:/r5/c1-Joint2:51", "legRF3": "PRM:/r4/c1/c2/c3-Joint2:43",
    "neck": "PRM:/r1/c1-Joint2:11", "headPan": "PRM:/r1/c1/c2-Joint2:12",
    "headTilt": "PRM:/r1/c1/c2/c3-Joint2:13", "mouth": "PRM:/r1/c1/c2/c3/c4-Joint2:14",
    "tailPan": "PRM:/r6/c2-Joint2:62", "tailTilt": "PRM:/r6/c1-Joint2:61",
    "earL": "PRM:/r1/c1/c2/c3/e5-Joint4:15", "earR": "PRM:/r1/c1/c2/c3/e6-Joint4:16",
    "ledF1": "PRM:/r1/c1/c2/c3/la-LED3:la", "ledF14": "PRM:/r1/c1/c2/c3/ln-LED3:ln",
    "ledBFC": "PRM:/lu-LED3:lu", "ledBRW": "PRM:/lz-LED3:lz",
    "ledHC": "PRM:/r1/c1/c2/c3/l1-LED2:l1", "ledWIFI": "PRM:/r1/c1/c2/c3/l6-LED2:l6",
    "accelX": "PRM:/a1-Sensor:a1", "accelZ": "PRM:/a3-Sensor:a3",
    "pawLF": "PRM:/r2/c1/c2/c3/c4-Sensor:24", "pawRH": "PRM:/r5/c1/c2/c3/c4-Sensor:54",
    "chinSensor": "PRM:/r1/c1/c2/c3/c4/s5-Sensor:s5", "WIFIswitch": "PRM:/b1-Sensor:b1",
    "headSensor": "PRM:/r1/c1/c2/c3/t1-Sensor:t1", "backSensorR": "PRM:/t2-Sensor:t2",
    "backSensorM": "PRM:/t3-Sensor:t3", "backSensorF": "PRM:/t4-Sensor:t4",
    "distanceNear": "PRM:/r1/c1/c2/c3/p1-Sensor:p1", "distance": "PRM:/r1/c1/c2/c3/p2-Sensor:p2",
    "distanceChest": "PRM:/p1-Sensor:p1",
}  # fmt: skip

URBI_ORDER = [
    "legLF1",
    "legLF2",
    "legLF3",
    "legLH1",
    "legLH2",
    "legLH3",
    "legRH1",
    "legRH2",
    "legRH3",
    "legRF1",
    "legRF2",
    "legRF3",
    "neck",
    "headPan",
    "headTilt",
    "tailTilt",
    "tailPan",
    "mouth",
]
# ERS7Info.h outputs 0..17: LFr, RFr, LBk, RBk {rotor, elvtr, knee}, NECK {tilt, pan, nod}, TAIL
# {tilt, pan}, MOUTH. URBI's LH (left hind) is Tekkotsu's LBk, RH is RBk, headTilt is the nod.
TEKKOTSU_ORDER = [
    "legLF1",
    "legLF2",
    "legLF3",
    "legRF1",
    "legRF2",
    "legRF3",
    "legLH1",
    "legLH2",
    "legLH3",
    "legRH1",
    "legRH2",
    "legRH3",
    "neck",
    "headPan",
    "headTilt",
    "tailTilt",
    "tailPan",
    "mouth",
]


def test_every_joint_has_its_ini_range():
    assert {j.name for j in ers7.JOINTS} == set(INI_RANGES)
    for name, rng in INI_RANGES.items():
        assert ers7.joint(name).range_deg == rng


@pytest.mark.parametrize("name", sorted(LOCATORS))
def test_locators(name):
    assert ers7.device(name).locator == LOCATORS[name]


def test_joint_orders():
    assert list(ers7.URBI_JOINT_ORDER) == URBI_ORDER
    assert list(ers7.TEKKOTSU_JOINT_ORDER) == TEKKOTSU_ORDER
    assert [ers7.joint(n).tekkotsu_index for n in TEKKOTSU_ORDER] == list(range(18))
    assert ers7.joint("earL").tekkotsu_index == 45 and ers7.joint("earR").tekkotsu_index == 46


def test_leds_fill_tekkotsu_slots_18_to_43():
    assert len(ers7.LEDS) == 26
    assert sorted(led.tekkotsu_index for led in ers7.LEDS) == list(range(18, 44))
    assert ers7.device("modeB").tekkotsu_index == 22  # headC, headW, modeR, modeG, modeB, wless
    assert ers7.device("ledF1").tekkotsu_index == 24  # faceA
    assert ers7.device("ledBFC").tekkotsu_index == 38  # bkFrC


def test_buttons_and_sensors_in_tekkotsu_order():
    assert [b.name for b in ers7.BUTTONS] == [
        "pawLF", "pawRF", "pawLH", "pawRH", "chinSensor", "headSensor",
        "backSensorF", "backSensorM", "backSensorR", "WIFIswitch",
    ]  # fmt: skip
    assert [b.tekkotsu_index for b in ers7.BUTTONS] == list(range(10))
    assert [s.tekkotsu_index for s in ers7.SENSORS] == list(range(6))
    assert ers7.device("distanceFar") is ers7.device("distance")  # compat.u alias


def test_sony_touch_thresholds():
    assert (ers7.device("headSensor").on_threshold, ers7.device("headSensor").off_threshold) == (
        9,
        9,
    )
    assert ers7.device("backSensorF").on_threshold == 12
    assert (ers7.device("backSensorM").on_threshold, ers7.device("backSensorM").off_threshold) == (
        14,
        10,
    )
    assert ers7.device("backSensorR").wire_range == (0, 60)


def test_limits_are_inside_the_ini_range_and_sony_limits():
    for j in ers7.JOINTS:
        lo, hi = j.limit
        rlo, rhi = j.range
        assert rlo <= lo < hi <= rhi, j.name
    # Sony's software limits (deg): neck tilt -75..0, pan -88..88, tail pan -45..45, mouth -55..-3.
    assert ers7.joint("neck").limit == pytest.approx((math.radians(-75), 0.0))
    assert ers7.joint("headPan").limit == pytest.approx((math.radians(-88), math.radians(88)))
    assert ers7.joint("tailPan").limit == pytest.approx((math.radians(-45), math.radians(45)))
    assert ers7.joint("mouth").limit == pytest.approx((math.radians(-55), math.radians(-3)))


def test_clamp_and_max_speeds():
    pan = ers7.joint("headPan")
    assert pan.clamp(10.0) == pan.limit[1] and pan.clamp(-10.0) == pan.limit[0]
    assert pan.clamp(0.1) == 0.1
    assert ers7.joint("legLF1").max_speed == 4.865 and ers7.joint("legRH3").max_speed == 5.280
    assert ers7.joint("headPan").max_speed == 10.057 and ers7.joint("neck").max_speed == 3.185


def test_unit_conversions_round_trip():
    assert ers7.to_si("headPan", 180.0) == pytest.approx(math.pi)
    assert ers7.to_wire("headPan", math.pi / 2) == pytest.approx(90.0)
    assert ers7.to_si("distanceNear", 50.0) == pytest.approx(0.5)  # cm -> m
    assert ers7.to_si("accelZ", -9.81) == -9.81
    assert ers7.to_si("backSensorF", 30) == 30  # raw AD units stay raw
    for dev in ("legLF2", "distance", "accelY", "ledF3"):
        assert ers7.to_wire(dev, ers7.to_si(dev, 12.5)) == pytest.approx(12.5)
    assert ers7.openr_to_si(ers7.si_to_openr(0.123456)) == pytest.approx(0.123456)


def test_camera_microphone_and_timing():
    assert (ers7.CAMERA.width, ers7.CAMERA.height) == (208, 160)
    assert ers7.CAMERA.resolutions == {0: (208, 160), 1: (104, 80), 2: (52, 40)}
    assert [round(math.degrees(a), 1) for a in ers7.CAMERA.fov] == [56.9, 45.2]
    assert (
        ers7.CAMERA.default_jpegfactor == 80
        and ers7.CAMERA.formats[ers7.CAMERA.default_format] == "jpeg"
    )
    mic = ers7.MICROPHONE
    assert (mic.rate, mic.bits, mic.channels, mic.buffer_bytes) == (16000, 16, 2, 2048)
    assert mic.frames_per_buffer == 512 and mic.buffer_duration == pytest.approx(0.032)
    assert (
        ers7.TIMING.cycle_ms == 32
        and ers7.TIMING.frame * ers7.TIMING.frames_per_buffer == ers7.TIMING.cycle
    )


def test_walk_model_is_walk_prm():
    walk = ers7.WALK
    assert (walk.max_forward, walk.max_backward, walk.max_turn, walk.min_period) == (
        0.160,
        0.156,
        2.03,
        0.67,
    )
    assert walk.max_speed(1.0) == walk.max_forward and walk.max_speed(-0.1) == walk.max_backward


def test_unknown_device_is_a_clear_error():
    with pytest.raises(UnknownName, match="JOINTS, LEDS"):
        ers7.device("tail")
    with pytest.raises(KeyError, match="no ERS-7 device named 'tail'"):
        ers7.device("tail")
    with pytest.raises(KeyError, match="not an ERS-7 joint"):
        ers7.joint("accelX")
