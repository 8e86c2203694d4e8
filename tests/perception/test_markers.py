import numpy as np
import pytest

from skillpoint.perception import MarkerStyle, mark
from skillpoint.perception.markers import assign_markers, layout_labels
from skillpoint.types import Point, PointingResult, SceneImages

OBJECTS = ["small gear", "large gear"]
LOCATIONS = ["left shaft"]


def _images(w=320, h=240):
    rng = np.random.default_rng(1)
    return SceneImages(
        {n: rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for n in ("object", "current", "goal")}
    )


POINTS = PointingResult(
    points=(
        Point("object", "small gear", 40, 40),
        Point("current", "small gear", 100, 120),
        Point("current", "large gear", 104, 124),
        Point("current", "left shaft", 0, 0),
        Point("goal", "large gear", 319, 239),
    )
)


def test_one_id_space_in_point_order_with_kinds():
    scene = mark(_images(), POINTS, OBJECTS, LOCATIONS)
    assert [(m.id, m.image, m.label, m.kind) for m in scene.markers] == [
        (1, "object", "small gear", "object"),
        (2, "current", "small gear", "object"),
        (3, "current", "large gear", "object"),
        (4, "current", "left shaft", "location"),
        (5, "goal", "large gear", "object"),
    ]
    assert scene.marker(4).label == "left shaft"
    assert [m.id for m in scene.in_image("current")] == [2, 3, 4]
    assert scene.table()[0] == {
        "id": 1,
        "image": "object",
        "label": "small gear",
        "u": 40,
        "v": 40,
        "kind": "object",
    }


def test_marking_is_deterministic_and_does_not_touch_the_input():
    images = _images()
    before = {k: v.copy() for k, v in images.images.items()}
    a = mark(images, POINTS, OBJECTS, LOCATIONS)
    b = mark(images, POINTS, OBJECTS, LOCATIONS)
    for name in ("object", "current", "goal"):
        assert np.array_equal(a.images[name], b.images[name])
        assert np.array_equal(images.images[name], before[name])
        assert a.images[name].dtype == np.uint8 and a.images[name].shape == (240, 320, 3)
    assert a.source is images


def test_marker_colours_at_the_points_by_kind():
    style = MarkerStyle()
    scene = mark(_images(), POINTS, OBJECTS, LOCATIONS, style)
    assert tuple(scene.images["object"][40, 40]) == style.object_rgb
    assert tuple(scene.images["current"][1, 1]) == style.location_rgb
    # an image without points is left as it was
    empty = PointingResult(points=(Point("goal", "large gear", 160, 120),))
    marked = mark(_images(), empty, OBJECTS, LOCATIONS)
    assert np.array_equal(marked.images["object"], _images().images["object"])


def test_different_ids_draw_different_pixels():
    images = _images()
    a = mark(images, POINTS, OBJECTS, LOCATIONS, MarkerStyle(start_id=1))
    b = mark(images, POINTS, OBJECTS, LOCATIONS, MarkerStyle(start_id=7))
    assert not np.array_equal(a.images["current"], b.images["current"])


def test_labels_stay_inside_and_apart():
    pts = [(0.0, 0.0), (319.0, 239.0), (160.0, 120.0), (163.0, 121.0), (158.0, 118.0)]
    boxes = layout_labels(pts, [(30, 24)] * len(pts), 320, 240, gap=8)
    for x0, y0, x1, y1 in boxes:
        assert 0 <= x0 < x1 <= 320 and 0 <= y0 < y1 <= 240
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            a, b = boxes[i], boxes[j]
            overlap = max(0, min(a[2], b[2]) - max(a[0], b[0])) * max(0, min(a[3], b[3]) - max(a[1], b[1]))
            assert overlap == 0, (i, j, a, b)


def test_font_scales_with_the_image():
    style = MarkerStyle()
    assert style.font_px(1024, 1024) > style.font_px(512, 512) >= style.min_font_px
    assert style.font_px(64, 64) == style.min_font_px


def test_labels_must_be_asked_names():
    with pytest.raises(ValueError, match="exactly one"):
        assign_markers(PointingResult(points=(Point("goal", "spacer", 1, 1),)), OBJECTS, LOCATIONS)
    with pytest.raises(ValueError, match="outside"):
        mark(_images(), PointingResult(points=(Point("goal", "large gear", 400, 1),)), OBJECTS, LOCATIONS)


def _keep_out(u, v, gap):
    """Hand-written twin of the layout's rule: pixels within gap - 1 of a point belong to its dot."""
    return (round(u) - gap + 1, round(v) - gap + 1, round(u) + gap, round(v) + gap)


def _overlap(a, b):
    return max(0, min(a[2], b[2]) - max(a[0], b[0])) * max(0, min(a[3], b[3]) - max(a[1], b[1]))


def test_a_label_goes_round_another_marker_s_dot():
    # A's first choice, NE, would be (100 + 8, 100 - 8 - 24) = (108, 68) to (138, 92): it holds B's
    # dot at (120, 80). NW, (100 - 8 - 30, 68) to (92, 92), is free, so A's label goes there. B's NE,
    # (128, 48) to (158, 72), touches neither A's dot nor A's box.
    boxes = layout_labels([(100.0, 100.0), (120.0, 80.0)], [(30, 24)] * 2, 320, 240, gap=8)
    assert boxes == [(62, 68, 92, 92), (128, 48, 158, 72)]


GRID = [(100.0 + 20 * i, 100.0 + 20 * j) for j in range(3) for i in range(3)]
"""Nine dots 20 px apart: every label's eight nearest positions cover a dot or another label."""


def test_no_label_covers_a_dot_in_a_dense_cluster():
    boxes = layout_labels(GRID, [(30, 24)] * len(GRID), 256, 256, gap=8)
    for i, box in enumerate(boxes):
        assert 0 <= box[0] < box[2] <= 256 and 0 <= box[1] < box[3] <= 256
        for j, (u, v) in enumerate(GRID):
            assert _overlap(box, _keep_out(u, v, 8)) == 0, (i, box, j)


def test_a_label_that_cannot_stay_beside_its_dot_moves_out_rather_than_cover_one():
    # The grid's centre (120, 120), laid out first: each of its eight positions at distance 8 holds a
    # neighbour's dot (NE (128, 88)-(158, 112) holds (140, 100), N (105, 88)-(135, 112) holds
    # (120, 100), ...). One box size further out, NE is (120 + 8 + 30, 120 - 8 - 2 * 24) = (158, 64)
    # to (188, 88), clear of every dot: the label goes there, its leader line crossing under a dot.
    boxes = layout_labels([GRID[4], *GRID[:4], *GRID[5:]], [(30, 24)] * 9, 256, 256, gap=8)
    assert boxes[0] == (158, 64, 188, 88)


def test_every_dot_of_a_dense_cluster_is_drawn_whole():
    # Drawn markers: a dot's disc looks exactly as it does with its marker alone on the image (leader
    # lines are drawn under the dots, so only a label box could change it).
    from skillpoint.perception.markers import draw_markers
    from skillpoint.types import Marker

    image = np.full((256, 256, 3), 90, np.uint8)
    markers = [
        Marker(id=i + 1, image="current", label="small gear", u=u, v=v, kind="object")
        for i, (u, v) in enumerate(GRID)
    ]
    drawn = draw_markers(image, markers)
    ys, xs = np.mgrid[0:256, 0:256]
    radius = 4  # inside the 5 px halo a 256 px image gets (font 12 px: dot 3 + 2 x border 1)
    for m in markers:
        alone = draw_markers(image, [m])
        disc = (xs - round(m.u)) ** 2 + (ys - round(m.v)) ** 2 <= radius**2
        assert np.array_equal(drawn[disc], alone[disc]), m.id
