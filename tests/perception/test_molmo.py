"""The transformers path of the molmo pointer on a tiny, randomly initialised Molmo2.

What runs for real: variant detection from the saved config, `AutoModelForImageTextToText` loading
from the temporary directory, dtype/device placement, `generate`, decoding, parsing, and the point
bookkeeping. What is stood in: the processor. Molmo2's image processor needs torchvision, which
cannot be installed beside this project's CPU build of torch, so a text-only processor (a tiny
vocabulary, no image tokens) takes its place, and the image itself never reaches the model here.
"""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from skillpoint.errors import ConfigError  # noqa: E402
from skillpoint.perception import MolmoConfig, MolmoPointer  # noqa: E402
from skillpoint.perception.molmo import detect_variant  # noqa: E402
from skillpoint.types import SceneImages  # noqa: E402

VOCAB = 64
# Token 0 decodes to a whole Molmo2 answer: a model whose logits are all equal always emits it.
POINT_TOKEN = '<points coords="1 1 500 250">gear</points>'


def _tiny_config():
    return transformers.Molmo2Config(
        vision_config={
            "hidden_size": 16,
            "intermediate_size": 32,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "num_key_value_heads": 2,
            "head_dim": 8,
            "image_size": [28, 28],
            "patch_size": 14,
        },
        adapter_config={
            "vision_feature_layer": [-1],
            "hidden_size": 16,
            "num_attention_heads": 2,
            "num_key_value_heads": 2,
            "head_dim": 8,
            "intermediate_size": 32,
            "text_hidden_size": 32,
        },
        text_config={
            "hidden_size": 32,
            "num_attention_heads": 2,
            "num_key_value_heads": 1,
            "head_dim": 16,
            "vocab_size": VOCAB,
            "additional_vocab_size": 8,
            "num_hidden_layers": 1,
            "intermediate_size": 64,
            "max_position_embeddings": 256,
        },
        image_start_token_id=VOCAB,
        low_res_image_start_token_id=VOCAB + 1,
        image_end_token_id=VOCAB + 2,
        image_patch_id=VOCAB + 3,
        frame_start_token_id=VOCAB + 4,
        frame_end_token_id=VOCAB + 5,
    )


class _Tokenizer:
    def decode(self, ids, skip_special_tokens=True):
        return "".join(POINT_TOKEN if int(i) == 0 else f"<{int(i)}>" for i in ids)


class _TextOnlyProcessor:
    """Stands in for Molmo2Processor: tokenises the text question, drops the image."""

    tokenizer = _Tokenizer()

    def __init__(self):
        self.seen = []

    def apply_chat_template(self, messages, **kwargs):
        content = messages[0]["content"]
        assert content[0]["type"] == "image" and content[0]["image"].size == (40, 20)
        text = content[1]["text"]
        self.seen.append(text)
        ids = torch.tensor([[1 + (ord(c) % (VOCAB - 1)) for c in text]])
        return {"input_ids": ids, "attention_mask": torch.ones_like(ids)}


@pytest.fixture(scope="module")
def tiny_molmo2(tmp_path_factory):
    torch.manual_seed(0)
    model = transformers.Molmo2ForConditionalGeneration(_tiny_config())
    with torch.no_grad():
        model.model.language_model.norm.weight.zero_()  # all logits 0: greedy decoding emits token 0
    path = tmp_path_factory.mktemp("molmo2-tiny")
    model.save_pretrained(path)
    return path


def test_detects_molmo2_from_the_saved_config(tiny_molmo2, tmp_path):
    assert detect_variant(str(tiny_molmo2), local_files_only=True) == "molmo2"
    transformers.BertConfig(
        hidden_size=8, num_hidden_layers=1, num_attention_heads=2, intermediate_size=8
    ).save_pretrained(tmp_path)
    with pytest.raises(ConfigError, match="not a Molmo"):
        detect_variant(str(tmp_path), local_files_only=True)
    with pytest.raises(ConfigError, match="cannot read"):
        detect_variant(str(tmp_path / "nothing-here"), local_files_only=True)


def test_tiny_molmo2_loads_generates_and_points(tiny_molmo2, monkeypatch):
    processor = _TextOnlyProcessor()
    monkeypatch.setattr(transformers.AutoProcessor, "from_pretrained", lambda *a, **k: processor)
    config = MolmoConfig(model_id=str(tiny_molmo2), device="cpu", max_new_tokens=3, local_files_only=True)
    pointer = MolmoPointer(config)
    images = SceneImages({n: np.zeros((20, 40, 3), np.uint8) for n in ("object", "current", "goal")})
    result = pointer.point(images, ["small gear"], ["left shaft"])

    model, _ = pointer.load()
    assert type(model).__name__ == "Molmo2ForConditionalGeneration"
    assert pointer.variant == "molmo2"
    assert sorted(processor.seen) == sorted(
        ["Point to the small gear."] * 3 + ["Point to the left shaft."] * 2
    )
    assert len(result.calls) == 5
    assert all(c.usage["completion_tokens"] == 3 and c.backend == "molmo" for c in result.calls)
    assert {c.finish_reason for c in result.calls} == {"length"}  # 3 tokens, the whole budget
    assert result.calls[0].response.startswith(POINT_TOKEN)
    # (500, 250) on 0-1000 of a 40x20 image
    assert {(p.u, p.v) for p in result.points} == {(19.5, 4.5)}
    assert len(result.points) == 5 and result.missing == ()


def test_model_and_processor_come_together():
    with pytest.raises(ConfigError, match="both"):
        MolmoPointer(model=object())


@pytest.mark.parametrize(("completion_tokens", "finish"), [(12, "stop"), (200, "length")])
def test_each_call_records_why_generation_stopped(monkeypatch, completion_tokens, finish):
    config = MolmoConfig(variant="molmo2", max_new_tokens=200)
    pointer = MolmoPointer(config, model=object(), processor=object())
    usage = {"prompt_tokens": 5, "completion_tokens": completion_tokens}
    answer = '<points coords="1 1 500 500">g</points>'
    monkeypatch.setattr(pointer, "ask", lambda pixels, prompt: (answer, usage))
    images = SceneImages({n: np.zeros((20, 40, 3), np.uint8) for n in ("object", "current", "goal")})
    result = pointer.point(images, ["gear"], [])
    assert [c.finish_reason for c in result.calls] == [finish] * 3
    assert len(result.points) == 3
