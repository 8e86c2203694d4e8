"""`skillpoint.seeds`: one purpose per seed, and the sealed test split reached only by name."""

import re
from pathlib import Path

import pytest

from skillpoint.bench.execute import ExecuteConfig
from skillpoint.data.collect import CollectConfig
from skillpoint.errors import ConfigError
from skillpoint.runs import RunConfig
from skillpoint.seeds import DEV_SEED, SPLITS, check_range, split_of, start_of

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("seed", "split"),
    [
        (0, "train"),
        (99_999, "train"),
        (100_000, "dev"),
        (499_999, "dev"),
        (500_000, "test"),
        (999_999, "test"),
        (1_000_000, None),
        (-1, None),
    ],
)
def test_every_seed_has_one_split_and_the_edges_fall_where_the_table_says(seed, split):
    assert split_of(seed) == split


def test_the_defaults_are_development_seeds():
    assert DEV_SEED == start_of("dev") == 100_000
    assert split_of(RunConfig().seed) == "dev" and split_of(RunConfig(seed=None).seed) == "dev"
    config = ExecuteConfig(episodes=50)
    assert config.split == "dev" and config.first_seed == DEV_SEED
    assert ExecuteConfig(episodes=3, split="test").first_seed == 500_000


def test_a_bench_reaches_the_test_split_only_when_it_names_it():
    refused = r"seeds 500000\.\.500019 are not all in the dev split.*--split test"
    with pytest.raises(ConfigError, match=refused):
        ExecuteConfig(episodes=20, first_seed=500_000)
    with pytest.raises(ConfigError, match=r"499990\.\.500009.*499990: dev, 500009: test"):
        ExecuteConfig(episodes=20, first_seed=499_990)  # a range that runs over into the test split
    with pytest.raises(ConfigError, match="not all in the test split"):
        ExecuteConfig(episodes=5, first_seed=100_000, split="test")
    with pytest.raises(ConfigError, match="benches use dev or test"):
        ExecuteConfig(episodes=5, split="train")
    check_range(500_000, 500_000, "test")  # the whole test split is fine when named
    with pytest.raises(ConfigError):
        check_range(500_000, 500_001, "test")  # one past its end


def test_demonstrations_come_from_the_train_split_only():
    CollectConfig(skill="pick", episodes=1, seed=99_999)
    with pytest.raises(ConfigError, match="seed 100000 is in the dev split: demonstrations come from"):
        CollectConfig(skill="pick", episodes=1, seed=100_000)


def test_no_test_or_benchmark_names_a_seed_of_the_sealed_split():
    """A literal 500000-999999 (with or without underscores) in tests/ or benchmarks/ would be a
    sealed seed used in development; this file's own edge cases are the exception."""
    pattern = re.compile(r"(?<![\w.])([5-9]_?\d{2}_?\d{3})(?![\w.])")
    low, high = SPLITS["test"].start, SPLITS["test"].stop
    found = []
    for path in [*ROOT.joinpath("tests").rglob("*.py"), *ROOT.joinpath("benchmarks").rglob("*.py")]:
        if path.name == Path(__file__).name:
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            for m in pattern.finditer(line):
                if low <= int(m.group(1).replace("_", "")) < high:
                    found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)
