import json
import threading
import time

import numpy as np
import pytest

from mocks.chat_server import Reply, ScriptedChatServer
from skillpoint.errors import BackendUnavailableError, ConfigError
from skillpoint.perception import OpenAIPointer, OpenAIPointerConfig, OraclePointer
from skillpoint.types import SceneImages
from skillpoint.vlm import VLMConfig

OBJECTS = ["small gear", "large gear"]
LOCATIONS = ["left shaft", "right shaft"]


def _images(w=200, h=100):
    rng = np.random.default_rng(0)
    return SceneImages(
        {n: rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for n in ("object", "current", "goal")}
    )


def test_oracle_orders_points_and_records_missing_and_out_of_image():
    points = {
        "goal": {"large gear": (10, 10), "small gear": (20, 20), "left shaft": (30, 30)},
        "current": {"small gear": (5, 5), "large gear": (500, 5), "right shaft": (199.4, 99.4)},
        "object": {"small gear": (1, 1), "large gear": (2, 2), "left shaft": (3, 3)},
    }
    result = OraclePointer(points).point(_images(), OBJECTS, LOCATIONS)
    got = [(p.image, p.label) for p in result.points]
    assert got == [
        ("object", "small gear"),
        ("object", "large gear"),  # locations are never asked on the object image
        ("current", "small gear"),
        ("current", "right shaft"),
        ("goal", "small gear"),
        ("goal", "large gear"),
        ("goal", "left shaft"),
    ]
    assert set(result.missing) == {
        ("current", "large gear"),  # outside the 200x100 image: rejected
        ("current", "left shaft"),
        ("goal", "right shaft"),
    }
    assert result.calls == ()


def test_oracle_from_a_callable_is_read_each_time():
    state = {"current": {"small gear": (5.0, 5.0)}}
    pointer = OraclePointer(lambda: state)
    assert pointer.point(_images(), OBJECTS, LOCATIONS).points[0].u == 5.0
    state["current"] = {"small gear": (7.0, 5.0)}
    assert pointer.point(_images(), OBJECTS, LOCATIONS).points[0].u == 7.0


def test_oracle_rejects_bad_tables():
    with pytest.raises(ConfigError, match="unknown images"):
        OraclePointer({"side": {}})
    with pytest.raises(ConfigError, match=r"\(u, v\)"):
        OraclePointer({"goal": {"a": (1, 2, 3)}})
    with pytest.raises(ConfigError, match="unique"):
        OraclePointer({}).point(_images(), ["a", "a"], [])


ARRIVALS: list[float] = []


def _json_reply(body):
    """Answer a JSON-format pointing request: read which image it is from the prompt."""
    ARRIVALS.append(time.monotonic())
    content = body["messages"][0]["content"]
    assert content[0]["type"] == "image_url" and content[0]["image_url"]["url"].startswith(
        "data:image/png;base64,"
    )
    text = content[1]["text"]
    names = body["response_format"]["json_schema"]["schema"]["properties"]["points"]["items"]["properties"]
    asked = names["label"]["enum"]
    if "parts alone" in text:
        assert asked == OBJECTS
        pts = [{"label": "small gear", "x": 500, "y": 500}, {"label": "large gear", "x": None, "y": None}]
    else:
        assert asked == OBJECTS + LOCATIONS
        pts = [{"label": "The Small-Gear", "x": 250, "y": 1000}, {"label": "left shaft", "x": 1200, "y": 10}]
    return Reply(json.dumps({"points": pts}), delay_s=0.3)


def test_openai_pointer_json_format_concurrent_and_validated():
    with ScriptedChatServer([_json_reply] * 3) as server:
        cfg = OpenAIPointerConfig(
            vlm=VLMConfig(model="gpt-4.1", base_url=server.base_url), format="json-1000"
        )
        ARRIVALS.clear()
        result = OpenAIPointer(cfg).point(_images(), OBJECTS, LOCATIONS)
        assert len(server.chat_requests) == 3
    # each reply takes 0.3 s: asked one after another, the requests would arrive >= 0.3 s apart
    assert max(ARRIVALS) - min(ARRIVALS) < 0.25, "the three images should be asked concurrently"
    by_key = {(p.image, p.label): (p.u, p.v) for p in result.points}
    assert by_key[("object", "small gear")] == pytest.approx((99.5, 49.5))
    assert by_key[("current", "small gear")] == pytest.approx((49.5, 99.5))  # label matched loosely
    assert ("object", "large gear") in result.missing  # null: not visible
    assert ("current", "left shaft") in result.missing  # x = 1200 > 1000: outside, rejected
    assert len(result.calls) == 3 and all(c.backend == "openai" for c in result.calls)


def test_openai_pointer_molmo_format_asks_one_name_per_request():
    seen = []
    lock = threading.Lock()

    def reply(body):
        prompt = body["messages"][0]["content"][1]["text"]
        with lock:
            seen.append(prompt)
        assert "response_format" not in body
        if prompt == "Point to the large gear.":
            return Reply('<point x="50.0" y="50.0" alt="large gear">large gear</point>')
        return Reply("I cannot see that in the image.")

    with ScriptedChatServer(default=None) as server:
        server.push(*[reply] * 10)
        cfg = OpenAIPointerConfig(
            vlm=VLMConfig(model="allenai/Molmo-7B-D-0924", base_url=server.base_url), format="molmo"
        )
        result = OpenAIPointer(cfg).point(_images(), OBJECTS, LOCATIONS)
    assert len(seen) == 2 + 4 + 4
    assert sorted({p.image for p in result.points}) == ["current", "goal", "object"]
    assert all(p.label == "large gear" for p in result.points)
    assert len(result.missing) == 10 - 3


def test_openai_pointer_qwen25_format_maps_resized_pixels():
    text = '```json\n[{"point_2d": [98, 49], "label": "right shaft"}]\n```'
    with ScriptedChatServer([Reply(text)] * 3) as server:
        cfg = OpenAIPointerConfig(
            vlm=VLMConfig(model="qwen2.5vl:7b", base_url=server.base_url), format="qwen2.5"
        )
        result = OpenAIPointer(cfg).point(_images(196, 112), OBJECTS, LOCATIONS)  # its own input size
        assert "point_2d" in server.chat_requests[0].body["messages"][0]["content"][1]["text"]
    assert [(p.image, p.label, p.u, p.v) for p in result.points] == [
        ("current", "right shaft", 98.0, 49.0),
        ("goal", "right shaft", 98.0, 49.0),
    ]


def test_openai_pointer_server_down_is_an_error_not_missing():
    with ScriptedChatServer([Reply(status=503)] * 9) as server:
        cfg = OpenAIPointerConfig(
            vlm=VLMConfig(model="gpt-4.1", base_url=server.base_url, max_retries=1, backoff_s=0.001)
        )
        with pytest.raises(BackendUnavailableError, match="503"):
            OpenAIPointer(cfg).point(_images(), OBJECTS, LOCATIONS)


def test_pointer_config_validation():
    with pytest.raises(ConfigError, match="format"):
        OpenAIPointerConfig(format="xml")
