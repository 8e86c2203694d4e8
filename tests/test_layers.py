"""Imports flow one way (DESIGN): no module of skillpoint imports from a module above it."""

import ast
import subprocess
import sys
from pathlib import Path

import skillpoint

SRC = Path(skillpoint.__file__).parent

# The layers of DESIGN, lowest first. A module may import its own layer and the ones below.
LAYERS: list[tuple[str, ...]] = [
    # the vocabulary every stage shares
    (
        "skillpoint",
        "errors",
        "geometry",
        "primitives",
        "retry",
        "stats",
        "seeds",
        "types",
        "sensor",
        "cell",
        "photos",
        "robot",
        "checkpoint_files",
        "control",
    ),
    # one model client; running seeded jobs in worker processes or on Ray
    ("vlm", "parallel"),
    # the stages and the world, side by side
    ("sim", "perception", "reasoning", "policy", "data.store", "data.dataset", "data.lerobot", "data"),
    # skills (Move, learned and scripted), demonstrations, scene packs, training the learned pointer
    ("skills", "data.collect", "scenepack", "pointer"),
    # building the stages, what happens at a decision point, the loop
    ("stages", "decision_point", "agent"),
    # a robot behind a server: the client (the loop on a served robot) and the server; the session
    # an episode gets its robot from, in process or served
    ("remote", "session"),
    # what runs the loop: one run, the experiments, the report, the demo
    ("decide", "runs", "cellcheck", "report", "bench", "demo"),
    # the command line
    ("cli", "__main__"),
]
PEERS_MAY_NOT_IMPORT = {
    # Stage 1 and Stage 2 know nothing of the simulator or of torch policies.
    "perception": ("sim", "policy", "data"),
    "reasoning": ("sim", "policy", "data", "perception"),
    "vlm": ("sim", "policy", "perception", "reasoning"),
    "sim": ("perception", "reasoning", "policy", "data"),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(p for p in parts if p != "__init__")


def layer_key(module: str) -> str:
    """The longest LAYERS entry that names ``module`` (``skills.learned`` -> ``skills``)."""
    keys = [k for layer in LAYERS for k in layer]
    if module == "":
        return "skillpoint"
    hits = [k for k in keys if module == k or module.startswith(k + ".")]
    assert hits, f"skillpoint.{module} is in no layer of tests/test_layers.py: add it"
    return max(hits, key=len)


def rank(module: str) -> int:
    key = layer_key(module)
    return next(i for i, layer in enumerate(LAYERS) if key in layer)


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            if name == "skillpoint" or name.startswith("skillpoint."):
                found.add(name.removeprefix("skillpoint").removeprefix("."))
    return found


def violations(mine: str, others: set[str]) -> list[str]:
    """What is wrong with module ``mine`` importing ``others`` (module names without ``skillpoint.``)."""
    out = []
    for other in sorted(others):
        if rank(other) > rank(mine):
            out.append(
                f"skillpoint.{mine} (layer {rank(mine)}) imports skillpoint.{other} (layer {rank(other)})"
            )
        top_mine, top_other = layer_key(mine).split(".")[0], layer_key(other).split(".")[0]
        if top_other in PEERS_MAY_NOT_IMPORT.get(top_mine, ()):
            out.append(f"skillpoint.{mine} imports its peer skillpoint.{other}")
    return out


def test_no_module_imports_from_a_layer_above_it():
    found = [v for path in sorted(SRC.rglob("*.py")) for v in violations(module_name(path), imports(path))]
    assert not found, "\n".join(found)


def test_the_check_names_upward_and_peer_imports():
    assert violations("sim.env", {"agent"}) == [
        "skillpoint.sim.env (layer 2) imports skillpoint.agent (layer 4)"
    ]
    assert violations("data.store", {"data.collect"}) != []
    assert violations("perception.markers", {"sim.env"}) == [
        "skillpoint.perception.markers imports its peer skillpoint.sim.env"
    ]
    assert violations("bench.execute", {"agent", "sim.env", "types"}) == []


def test_perception_and_reasoning_import_neither_torch_nor_mujoco():
    code = (
        "import sys; import skillpoint.perception, skillpoint.reasoning, skillpoint.vlm; "
        "print(sorted(m for m in ('torch', 'mujoco', 'transformers', 'openai') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def module_imports(path: Path, modules: set[str]) -> set[str]:
    """The skillpoint modules ``path`` imports, anywhere in it (lazy and type-only imports included):
    ``from skillpoint.sim import views`` names ``sim.views``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            if name == "skillpoint" or name.startswith("skillpoint."):
                found.add(name.removeprefix("skillpoint").removeprefix("."))
    return found & modules


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = [stack.pop()]
            while group[-1] != v:
                group.append(stack.pop())
            if len(group) > 1:
                cycles.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_two_files_import_each_other_even_lazily_or_for_types():
    paths = {module_name(p): p for p in SRC.rglob("*.py")}
    graph = {m: module_imports(p, set(paths)) - {m} for m, p in paths.items()}
    assert import_cycles(graph) == []
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
