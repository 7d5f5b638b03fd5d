"""The layers of the house: planning/ never imports the vehicle side (gcs) or the synthetic
world (simworld); simworld never imports gcs. Checked on the source (every import statement,
lazy ones inside functions included), so a late import cannot hide a dependency."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# planning/evaluation.py scores rendered photos against the synthetic truth: it moves to
# simworld (issue 12); until then it is the one planning module allowed to import simworld.
ALLOWED = {("planning/evaluation.py", "simworld")}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def _violations(package: str, forbidden: set[str]) -> list[str]:
    bad = []
    for p in sorted((ROOT / package).rglob("*.py")):
        rel = p.relative_to(ROOT).as_posix()
        for top in _imports(p) & forbidden:
            if (rel, top) not in ALLOWED:
                bad.append(f"{rel} imports {top}")
    return bad


def test_planning_imports_neither_gcs_nor_the_synthetic_world():
    assert _violations("planning", {"gcs", "simworld", "tests", "tools"}) == []


def test_the_synthetic_world_does_not_import_the_vehicle_side():
    assert _violations("simworld", {"gcs", "tests", "tools"}) == []


def test_the_check_sees_lazy_imports(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from gcs.link import connect\n    import simworld.render\n")
    assert _imports(p) >= {"gcs", "simworld"}
