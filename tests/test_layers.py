"""Imports go one way (STYLE.md): model code -> the study layer -> the report layer -> the
command line. Read from the source with `ast` (every import, function-level ones included),
so a new upward import or a cycle between two parts of the package fails here."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "mbpaac"
# the part of mbpaac a module belongs to (its first name below mbpaac) -> its layer;
# every part not named here is model code (layer 0)
LAYERS = {"study": 1, "report": 2, "study_cli": 3, "cli": 3}


def _part(module: str) -> str:
    names = module.split(".")
    return names[1] if len(names) > 1 else "mbpaac"


def import_graph() -> dict[str, set[str]]:
    """part -> the other parts it imports."""
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        src = _part(".".join(rel.parts))
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "mbpaac":
                targets |= {f"mbpaac.{a.name}" for a in node.names}  # from mbpaac import x
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mbpaac."):
                targets.add(node.module)
            elif isinstance(node, ast.Import):
                targets |= {a.name for a in node.names if a.name.startswith("mbpaac.")}
        graph.setdefault(src, set()).update(_part(t) for t in targets if _part(t) != src)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph as [a, b, ..., a], or None."""
    state: dict[str, int] = {}           # 1 = on the current path, 2 = done
    path: list[str] = []

    def visit(node):
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        state[node] = 2
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_part_of_mbpaac_imports_a_layer_above_it():
    upward = sorted(f"{a} -> {b}" for a, bs in import_graph().items() for b in bs
                    if LAYERS.get(b, 0) > LAYERS.get(a, 0))
    assert upward == []


def test_the_parts_of_mbpaac_import_each_other_without_a_cycle():
    assert _cycle(import_graph()) is None


def test_the_cycle_finder_finds_a_cycle_and_an_upward_import_is_seen():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
    assert _part("mbpaac.study.spec") == "study" and LAYERS["report"] > LAYERS["study"]
