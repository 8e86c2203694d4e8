import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skillpoint.errors import PointParseError, SkillpointError
from skillpoint.perception.parsers import (
    PARSERS,
    get_parser,
    parse_json_points,
    parse_molmo,
    parse_molmo2,
    parse_qwen3,
    parse_qwen25,
    qwen25_input_size,
)

W, H = 640, 480


def test_molmo_single_point_percent_to_pixels():
    (p,) = parse_molmo(' <point x="61.5" y="40.8" alt="large gear">large gear</point>', W, H)
    assert p.label == "large gear"
    assert p.u == pytest.approx(0.615 * W - 0.5) and p.v == pytest.approx(0.408 * H - 0.5)


def test_molmo_multiple_points_with_indices_past_nine():
    attrs = " ".join(f'x{i}="{i * 5}.0" y{i}="{i * 4}.5"' for i in range(1, 12))
    pts = parse_molmo(f'<points {attrs} alt="gears">gears</points>', 100, 100)
    assert len(pts) == 11
    assert pts[9].u == pytest.approx(49.5) and pts[10].u == pytest.approx(54.5)  # x10, x11 in order


def test_molmo_values_over_100_land_outside_the_image():
    (p,) = parse_molmo('<point x="130.0" y="20.0" alt="gear">gear</point>', W, H)
    assert p.u > W


@pytest.mark.parametrize(
    "text",
    ["There are no shafts in this image.", "", '<point x="" y="1">a</point>', "<points alt='x'></points>"],
)
def test_molmo_no_point_raises_parse_error(text):
    with pytest.raises(PointParseError):
        parse_molmo(text, W, H)


def test_molmo2_coords_one_image():
    pts = parse_molmo2('<points coords="1 1 461 527 2 481 521">large gear</points>', [(1000, 500)])
    assert [(p.u, p.v, p.image_index) for p in pts] == [(460.5, 263.0, 0), (480.5, 260.0, 0)]
    assert {p.label for p in pts} == {"large gear"}


def test_molmo2_several_images_and_out_of_range_index():
    text = '<points coords="1 1 500 500;2 1 250 750;3 1 10 10" alt="gear">gear</points>'
    pts = parse_molmo2(text, [(100, 100), (200, 400)])
    assert [(p.image_index, p.u, p.v) for p in pts] == [(0, 49.5, 49.5), (1, 49.5, 299.5)]


def test_molmo2_without_coords_raises():
    with pytest.raises(PointParseError):
        parse_molmo2('<point x="10" y="20">a</point>', [(W, H)])


def test_qwen25_input_size_matches_smart_resize():
    assert qwen25_input_size(640, 480) == (644, 476)
    assert qwen25_input_size(512, 512) == (504, 504)
    w, h = qwen25_input_size(8000, 6000)
    assert w % 28 == 0 and h % 28 == 0 and w * h <= 28 * 28 * 16384
    w, h = qwen25_input_size(20, 20)
    assert w * h >= 56 * 56


def test_qwen25_point_in_resized_pixels_maps_back():
    text = '```json\n[\n\t{"point_2d": [322, 238], "label": "large gear"}\n]\n```'
    (p,) = parse_qwen25(text, W, H)
    assert p.label == "large gear"
    assert p.u == pytest.approx(322.5 * W / 644 - 0.5) and p.v == pytest.approx(238.5 * H / 476 - 0.5)


def test_qwen25_bbox_centre_and_truncated_output():
    text = (
        '[{"bbox_2d": [100, 50, 200, 150], "label": "small gear"}, '
        '{"point_2d": [10, 20], "label": "left shaft"}, {"point_2d": [30'
    )
    pts = parse_qwen25(text, 644, 476)  # resize is the identity here
    assert [(p.label, p.u, p.v) for p in pts] == [("small gear", 150.0, 100.0), ("left shaft", 10.0, 20.0)]


def test_qwen3_is_on_a_thousand_scale():
    (p,) = parse_qwen3('[{"point_2d": [500, 250], "label": "middle shaft"}]', W, H)
    assert (p.u, p.v) == pytest.approx((0.5 * W - 0.5, 0.25 * H - 0.5))


def test_plain_json_points_and_nulls():
    text = 'Sure: {"points": [{"label": "a", "x": 12, "y": 34}, {"label": "b", "x": null, "y": null}]}'
    (p,) = parse_json_points(text, W, H, "pixel")
    assert (p.label, p.u, p.v) == ("a", 12.0, 34.0)
    with pytest.raises(PointParseError):
        parse_json_points('{"points": [{"label": "b", "x": null, "y": null}]}', W, H)


@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity", "1e999", '"left"', "null"])
def test_one_bad_number_drops_only_its_point(bad):
    qwen = f'[{{"point_2d": [{bad}, 10], "label": "a"}}, {{"point_2d": [500, 250], "label": "b"}}]'
    assert [(p.label, p.u, p.v) for p in parse_qwen3(qwen, W, H)] == [("b", 0.5 * W - 0.5, 0.25 * H - 0.5)]
    plain = (
        f'{{"points": [{{"label": "a", "x": {bad}, "y": 1}}, {{"label": "b", "x": 12, "y": 34}}, '
        '{"label": "c", "x": 56, "y": 78}]}'
    )
    assert [(p.label, p.u, p.v) for p in parse_json_points(plain, W, H, "pixel")] == [
        ("b", 12.0, 34.0),
        ("c", 56.0, 78.0),
    ]
    pairs = f"[[{bad}, 1], [5, 6]]"
    assert [(p.u, p.v) for p in parse_json_points(pairs, W, H, "pixel")] == [(5.0, 6.0)]


@pytest.mark.parametrize("bad", ["nan", "inf", "x", "1e999"])
def test_molmo2_one_bad_point_drops_only_itself(bad):
    text = f'<points coords="1 1 {bad} 527 2 481 521 3 100 {bad} 4 200 200">gear</points>'
    pts = parse_molmo2(text, [(1000, 500)])
    assert [(p.u, p.v) for p in pts] == [(480.5, 260.0), (199.5, 99.5)]


def test_molmo_one_bad_point_of_several_drops_only_itself():
    pts = parse_molmo('<points x1="nan" y1="1" x2="50" y2="50" x3="10" y3="inf" alt="g">g</points>', 100, 100)
    assert [(p.u, p.v) for p in pts] == [(49.5, 49.5)]


def test_unknown_format_lists_the_valid_ones():
    with pytest.raises(ValueError, match="molmo2"):
        get_parser("xml")


_tag = st.builds(
    lambda tag, attrs, inner: f"<{tag} {attrs}>{inner}</{tag}>",
    st.sampled_from(["point", "points", "tracks"]),
    st.lists(
        st.builds(
            lambda k, v: f'{k}="{v}"',
            st.sampled_from(["x", "y", "x1", "y1", "x10", "y10", "coords", "alt"]),
            st.text(alphabet="0123456789 .-;:,eE", max_size=30)
            | st.sampled_from(["nan", "inf", "1e999", "9" * 400]),
        ),
        max_size=5,
    ).map(" ".join),
    st.text(max_size=10),
)
_jsonish = st.recursive(
    st.none()
    | st.booleans()
    | st.floats(allow_nan=True)
    | st.integers()
    | st.just(10**400)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(["point_2d", "bbox_2d", "x", "y", "label", "points", "point", "bbox"]),
            inner,
            max_size=4,
        )
    ),
    max_leaves=12,
).map(json.dumps)
_texts = st.text(max_size=200) | _tag | _jsonish | st.lists(_tag | _jsonish, max_size=3).map(" ".join)


@settings(max_examples=150, deadline=None)
@given(text=_texts, fmt=st.sampled_from(sorted(PARSERS)), w=st.integers(1, 4000), h=st.integers(1, 4000))
def test_fuzz_parsers_only_raise_point_parse_error(text, fmt, w, h):
    try:
        points = PARSERS[fmt](text, w, h)
    except PointParseError:
        return
    assert points
    assert all(math.isfinite(p.u) and math.isfinite(p.v) for p in points)


@settings(max_examples=100, deadline=None)
@given(text=_texts, n=st.integers(1, 3))
def test_fuzz_molmo2_multi_image(text, n):
    try:
        points = parse_molmo2(text, [(64, 48)] * n)
    except PointParseError:
        return
    assert all(0 <= p.image_index < n for p in points)


_point_lists = st.lists(
    st.fixed_dictionaries(
        {
            "label": st.sampled_from(["a", "b"]),
            "x": st.floats(allow_nan=True) | st.integers(-5, 2000) | st.none(),
            "y": st.floats(allow_nan=True) | st.integers(-5, 2000) | st.none(),
        }
    ),
    max_size=6,
).map(lambda pts: json.dumps({"points": pts}))
_slow_texts = _texts | _point_lists | st.lists(_texts | _point_lists, max_size=4).map("\n".join)


@pytest.mark.slow
@settings(max_examples=2000, deadline=None)
@given(text=_slow_texts, fmt=st.sampled_from(sorted(PARSERS)), w=st.integers(1, 4000), h=st.integers(1, 4000))
def test_fuzz_at_scale_parsers_raise_only_project_errors(text, fmt, w, h):
    try:
        points = PARSERS[fmt](text, w, h)
    except SkillpointError:
        return
    assert points
    assert all(math.isfinite(p.u) and math.isfinite(p.v) for p in points)


@pytest.mark.slow
@settings(max_examples=2000, deadline=None)
@given(text=_slow_texts, n=st.integers(1, 3))
def test_fuzz_at_scale_molmo2_multi_image(text, n):
    try:
        points = parse_molmo2(text, [(64, 48)] * n)
    except SkillpointError:
        return
    assert all(0 <= p.image_index < n and math.isfinite(p.u) and math.isfinite(p.v) for p in points)


@settings(max_examples=300, deadline=None)
@given(_point_lists)
def test_every_finite_json_point_is_kept(text):
    pts = json.loads(text)["points"]
    finite = [
        (p["label"], float(p["x"]), float(p["y"]))
        for p in pts
        if all(isinstance(p[k], int | float) and math.isfinite(p[k]) for k in ("x", "y"))
    ]
    try:
        got = parse_json_points(text, W, H, "pixel")
    except PointParseError:
        got = []
    assert [(p.label, p.u, p.v) for p in got] == finite


@pytest.mark.parametrize(
    "text",
    [
        '{"x": ' + "9" * 400 + ', "y": 1}',
        "[" + "9" * 400 + ", 1]",
        '{"point_2d": [NaN, 1]}',
        '{"points": [{"label": "a", "x": 0.0, "y": 1.7e308}]}',  # finite, but not once scaled to pixels
        '<point x="1e307" y="1">a</point>',
        '<point x="' + "9" * 400 + '" y="nan">a</point>',
        "[" * 5000,
    ],
)
def test_overflow_and_non_finite_values_are_not_points(text):
    for parser in PARSERS.values():
        try:
            points = parser(text, W, H)
        except PointParseError:
            continue
        assert all(math.isfinite(p.u) and math.isfinite(p.v) for p in points)
