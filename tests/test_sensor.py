"""Camera errors as data (`skillpoint.sensor`): noise profiles, calibration errors, camera setups."""

import math

import pytest

from skillpoint.errors import ConfigError
from skillpoint.sensor import (
    D405,
    D435,
    IDEAL,
    PROFILES,
    CalibrationError,
    CameraSetup,
    DepthNoise,
    profile,
)


def test_ideal_profile_is_exact_and_d435_is_not():
    assert IDEAL.exact
    assert DepthNoise(name="mine").exact  # the name is no error
    assert not D435.exact and not D405.exact
    assert not DepthNoise(name="holes", hole_fraction=0.01).exact
    assert not DepthNoise(name="range", max_z_m=3.0).exact


def test_sigma_grows_with_the_square_of_the_distance():
    noise = DepthNoise(name="stereo", sigma_1m_m=0.004)
    assert noise.sigma_at(1.0) == pytest.approx(0.004)
    assert noise.sigma_at(1.0) / noise.sigma_at(0.5) == pytest.approx(4.0)
    assert noise.sigma_at(2.0) / noise.sigma_at(1.0) == pytest.approx(4.0)
    assert IDEAL.sigma_at(1.0) == 0.0


def test_sigma_includes_the_depth_unit_quantisation():
    assert D435.sigma_at(0.0) == pytest.approx(0.001 / math.sqrt(12))
    assert D405.sigma_at(0.0) == pytest.approx(0.0001 / math.sqrt(12))
    expected = math.sqrt((0.0037 * 0.7**2) ** 2 + 0.001**2 / 12)
    assert D435.sigma_at(0.7) == pytest.approx(expected)
    assert D435.sigma_at(0.7) > D435.sigma_1m_m * 0.7**2


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("sigma_1m_m", -0.001),
        ("hole_blob_px", -1.0),
        ("unit_m", float("nan")),
        ("rgb_sigma", float("inf")),
        ("hole_fraction", 1.5),
        ("dark_hole_p", 2.0),
        ("exposure_spread", 1.01),
        ("specular_level", 1.2),
        ("sigma_1m_m", 3.7),  # millimetres, not metres
        ("unit_m", 1.0),
        ("correlation_px", "1.5"),
    ],
)
def test_validation_refuses_bad_values_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        DepthNoise(name="bad", **{field: value})


def test_validation_refuses_an_empty_depth_range():
    with pytest.raises(ConfigError, match="min_z_m"):
        DepthNoise(name="bad", min_z_m=1.0, max_z_m=1.0)
    with pytest.raises(ConfigError, match="min_z_m"):
        DepthNoise(name="bad", min_z_m=2.0, max_z_m=1.0)


def test_validation_accepts_the_edges_of_the_ranges():
    DepthNoise(name="edge", hole_fraction=1.0, dark_hole_p=0.0, sigma_1m_m=0.05, unit_m=0.01)


def test_from_dict_round_trips_to_dict():
    for noise in PROFILES.values():
        assert DepthNoise.from_dict(noise.to_dict()) == noise
    custom = DepthNoise(name="cell", sigma_1m_m=0.002, unit_m=0.0005, hole_fraction=0.02)
    assert DepthNoise.from_dict(custom.to_dict()) == custom
    assert D435.to_dict()["name"] == "d435"
    assert D435.to_dict()["sigma_1m_m"] == 0.0037


def test_from_dict_takes_a_profile_with_overrides():
    noise = DepthNoise.from_dict({"profile": "d435", "hole_fraction": 0.05, "max_z_m": 2})
    assert noise.hole_fraction == 0.05 and noise.max_z_m == 2.0
    assert isinstance(noise.max_z_m, float)
    assert noise.sigma_1m_m == D435.sigma_1m_m and noise.baseline_m == D435.baseline_m
    assert DepthNoise.from_dict({"profile": "d405"}) == D405
    assert DepthNoise.from_dict({}) == IDEAL


def test_from_dict_overrides_are_validated():
    with pytest.raises(ConfigError, match="hole_fraction"):
        DepthNoise.from_dict({"profile": "d435", "hole_fraction": 3})
    with pytest.raises(ConfigError, match="malformed"):
        DepthNoise.from_dict({"sigma_1m_m": "lots"})


def test_from_dict_refuses_an_unknown_field_naming_it():
    with pytest.raises(ConfigError, match=r"unknown field.*'sigma_1m'"):
        DepthNoise.from_dict({"profile": "d435", "sigma_1m": 0.003})
    with pytest.raises(ConfigError, match="unknown camera profile 'kinect'"):
        DepthNoise.from_dict({"profile": "kinect"})


def test_profiles_are_named_and_unknown_ones_refused():
    assert set(PROFILES) == {"ideal", "d435", "d405"}
    assert profile("d435") is D435 and profile("ideal") is IDEAL
    with pytest.raises(ConfigError, match="d435"):
        profile("D435i")


@pytest.mark.parametrize("text", [None, "", "0", " 0 ", "none", "0,0"])
def test_calibration_parse_of_nothing_is_none(text):
    assert CalibrationError.parse(text).none
    assert CalibrationError.parse(text).label() == ""


def test_calibration_parse_reads_mm_and_degrees():
    calib = CalibrationError.parse("2,0.3")
    assert calib.translation_m == pytest.approx(0.002) and calib.rotation_deg == pytest.approx(0.3)
    assert not calib.none
    assert CalibrationError.parse(" 1.5 , 0 ").translation_m == pytest.approx(0.0015)
    assert CalibrationError.parse("50,5") == CalibrationError(0.05, 5.0)


@pytest.mark.parametrize("text", ["2", "2,0.3,1", "a,b", "2;0.3", "2 mm,0.3"])
def test_calibration_parse_refuses_malformed_text(text):
    with pytest.raises(ConfigError, match="MM,DEG"):
        CalibrationError.parse(text)


@pytest.mark.parametrize("text", ["60,0.3", "2,6", "-1,0", "0,-0.1", "nan,0"])
def test_calibration_parse_refuses_out_of_range_errors(text):
    with pytest.raises(ConfigError, match="calibration error"):
        CalibrationError.parse(text)


def test_calibration_label():
    assert CalibrationError(0.002, 0.3).label() == "calib 2 mm/0.3°"
    assert CalibrationError(0.0, 1.0).label() == "calib 0 mm/1°"
    assert CalibrationError().label() == ""


def test_camera_setup_parse_label_and_ideal():
    setup = CameraSetup.parse("d435", "2,0.3")
    assert setup.noise is D435 and setup.calibration == CalibrationError(0.002, 0.3)
    assert setup.label() == "d435 + calib 2 mm/0.3°"
    assert not setup.ideal
    assert CameraSetup.parse().label() == "ideal" and CameraSetup.parse().ideal
    assert CameraSetup().ideal and CameraSetup().label() == "ideal"
    assert CameraSetup.parse("d435").label() == "d435" and not CameraSetup.parse("d435").ideal
    only_calib = CameraSetup.parse("ideal", "1,0")
    assert not only_calib.ideal and only_calib.label() == "ideal + calib 1 mm/0°"


def test_camera_setup_parse_refuses_an_unknown_camera():
    with pytest.raises(ConfigError, match="unknown camera profile"):
        CameraSetup.parse("kinect")
    with pytest.raises(ConfigError, match="MM,DEG"):
        CameraSetup.parse("d435", "2")


def test_camera_setup_to_dict():
    data = CameraSetup.parse("d405", "2,0.3").to_dict()
    assert data["profile"] == "d405"
    assert data["calib_error_mm"] == pytest.approx(2.0)
    assert data["calib_error_deg"] == pytest.approx(0.3)
    assert data["label"] == "d405 + calib 2 mm/0.3°"
    assert CameraSetup().to_dict() == {
        "profile": "ideal",
        "calib_error_mm": 0.0,
        "calib_error_deg": 0.0,
        "label": "ideal",
    }
