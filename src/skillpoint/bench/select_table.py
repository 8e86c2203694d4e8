"""The table of experiment 1: its model (cells of k/n trials) and its renderings.

`SelectResults` holds the finished trials of one ``skillpoint bench select`` request and makes the
paper's Table 1 of them: rows are the packs' ``environment`` ("sim", "real-1", ...), columns are
(pointer + reasoner) x the packs' ``question`` (Pick, Insert), cells ``k/n (p%)`` with the Wilson 95 %
interval (`Cell`). It is written as ``results.json`` (`SelectResults.to_json`), printed as a rich table
(`render_table`) and saved as Markdown (`markdown_table`). The loop that fills it is
`skillpoint.bench.select.run_select`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from skillpoint.primitives import PRIMITIVES
from skillpoint.stats import format_rate, median, wilson_interval


class TableColumn(Protocol):
    """What the table reads of a column group (`skillpoint.bench.select.Column`)."""

    @property
    def id(self) -> str:
        """The column group's name."""
        ...

    @property
    def description(self) -> str:
        """What it is, in words."""
        ...

    def header(self) -> str:
        """Its name as the table prints it."""
        ...

    def to_json(self) -> dict[str, Any]:
        """Its ``results.json`` entry."""
        ...


class TablePack(Protocol):
    """What the table reads of a pack (`skillpoint.bench.select.PackRef`)."""

    @property
    def environment(self) -> str:
        """The pack's row (``sim``, ``real-1``, ...)."""
        ...

    @property
    def question(self) -> str:
        """The decision point's primitive."""
        ...


FORMAT = 1
"""Version of ``bench.json``, ``trials.jsonl`` and ``results.json``."""


def question_order(questions: Iterable[str]) -> tuple[str, ...]:
    """The table's question columns: pick, place, insert, done, then any other primitive.

    The paper's Pick and Insert, with the questions the richer tasks add, in the order they come.
    """
    first = ("pick", "place", "insert", "done")
    order = [*first, *(p for p in PRIMITIVES if p not in first)]
    present = set(questions)
    return tuple(q for q in order if q in present)


def environment_order(environments: Iterable[str]) -> tuple[str, ...]:
    """``sim`` first, then the others alphabetically (``real-1``, ``real-2``, ...)."""
    return tuple(sorted(set(environments), key=lambda e: (e != "sim", e)))


@dataclass(frozen=True)
class Cell:
    """One table cell: k right out of n trials.

    Attributes:
        k: trials scored right.
        n: trials finished.
        errors: trials without a valid decision (counted wrong, included in n).
        expected: trials requested.
    """

    k: int
    n: int
    errors: int
    expected: int

    @property
    def rate(self) -> float | None:
        """k/n, None when nothing finished."""
        return self.k / self.n if self.n else None

    @property
    def interval(self) -> tuple[float, float]:
        """Wilson 95 % interval of the rate."""
        return wilson_interval(self.k, self.n)

    def text(self) -> str:
        """``k/n (p%) [lo-hi]``, ``-`` when nothing finished."""
        return format_rate(self.k, self.n, interval=True) if self.n else "-"

    def to_json(self) -> dict[str, Any]:
        """The cell in ``results.json``."""
        lo, hi = self.interval
        return {
            "k": self.k,
            "n": self.n,
            "rate": self.rate,
            "wilson95": [round(lo, 4), round(hi, 4)],
            "errors": self.errors,
            "expected": self.expected,
            "text": self.text(),
        }


@dataclass(frozen=True)
class SelectResults:
    """The finished trials of one request, and the table they make.

    Attributes:
        columns: the column groups, in order.
        packs: the packs.
        trials_per_pack: trials requested per pack and column.
        records: every finished trial of the request (column, pack, trial, decision, score, ...).
        unavailable: column id -> why its remaining trials were skipped (server unreachable, ...).
        config: the request as JSON.
    """

    columns: tuple[TableColumn, ...]
    packs: tuple[TablePack, ...]
    trials_per_pack: int
    records: tuple[dict[str, Any], ...]
    unavailable: Mapping[str, str] = field(default_factory=dict)
    config: Mapping[str, Any] = field(default_factory=dict)

    @property
    def environments(self) -> tuple[str, ...]:
        """The table's rows."""
        return environment_order(p.environment for p in self.packs)

    @property
    def questions(self) -> tuple[str, ...]:
        """The sub-columns of every column group."""
        return question_order(p.question for p in self.packs)

    @property
    def expected(self) -> int:
        """Trials requested in all."""
        return len(self.columns) * len(self.packs) * self.trials_per_pack

    @property
    def complete(self) -> bool:
        """Whether every requested trial has finished."""
        return len(self.records) == self.expected

    def cell(self, environment: str, column: str, question: str) -> Cell | None:
        """The cell, or None when no pack has this environment and question."""
        packs = [p for p in self.packs if p.environment == environment and p.question == question]
        if not packs:
            return None
        ids = {p.id for p in packs}
        rows = [r for r in self.records if r["column"] == column and r["pack"] in ids]
        return Cell(
            k=sum(bool(r["correct"]) for r in rows),
            n=len(rows),
            errors=sum(r["decision"] is None for r in rows),
            expected=len(packs) * self.trials_per_pack,
        )

    def column_summary(self, column: str) -> dict[str, Any]:
        """Median latency and summed tokens of a column's finished trials."""
        rows = [r for r in self.records if r["column"] == column]
        tokens = {k: sum(int(r["tokens"].get(k, 0)) for r in rows) for k in ("prompt_tokens", "total_tokens")}
        return {
            "trials": len(rows),
            "median_latency_s": round(median(r["latency_s"] for r in rows), 4) if rows else None,
            "tokens": tokens,
            "unavailable": self.unavailable.get(column),
        }

    def to_json(self) -> dict[str, Any]:
        """``results.json``: config, columns, per-cell k/n with intervals, every trial."""
        table: dict[str, Any] = {}
        for env in self.environments:
            table[env] = {}
            for column in self.columns:
                table[env][column.id] = {}
                for q in self.questions:
                    cell = self.cell(env, column.id, q)
                    table[env][column.id][q] = None if cell is None else cell.to_json()
        packs: dict[str, dict[str, int]] = {}
        for p in self.packs:
            packs.setdefault(p.environment, {}).setdefault(p.question, 0)
            packs[p.environment][p.question] += 1
        return {
            "format": FORMAT,
            "experiment": "select",
            "complete": self.complete,
            "trials_finished": len(self.records),
            "trials_expected": self.expected,
            "config": dict(self.config),
            "environments": list(self.environments),
            "questions": list(self.questions),
            "columns": [{**c.to_json(), **self.column_summary(c.id)} for c in self.columns],
            "packs": packs,
            "table": table,
            "trials": sorted(self.records, key=lambda r: (r["column"], r["pack"], r["trial"])),
        }


def render_table(results: SelectResults) -> Any:
    """The paper's Table 1 as a rich table (rows: environments; columns: column x question)."""
    from rich.table import Table
    from rich.text import Text

    table = Table(
        title="Experiment 1: primitive selection, k/n (p%) [Wilson 95 %]",
        caption=Text("; ".join(f"{c.id}: {c.description}" for c in results.columns)),
        show_lines=True,
    )
    table.add_column("Env.")
    for column in results.columns:
        for q in results.questions:
            table.add_column(Text(f"{column.header()}\n{q.capitalize()}"), justify="center", overflow="fold")
    for env in results.environments:
        cells = []
        for column in results.columns:
            for q in results.questions:
                cell = results.cell(env, column.id, q)
                cells.append(Text("" if cell is None else cell.text()))
        table.add_row(Text(env), *cells)
    return table


def markdown_table(results: SelectResults) -> str:
    """The table as Markdown (one header row: ``column Question``)."""
    heads = [f"{c.header()} {q.capitalize()}" for c in results.columns for q in results.questions]
    lines = ["| Env. | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for env in results.environments:
        cells = []
        for column in results.columns:
            for q in results.questions:
                cell = results.cell(env, column.id, q)
                cells.append("" if cell is None else cell.text())
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
