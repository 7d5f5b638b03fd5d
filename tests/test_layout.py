"""The layers of the house, checked on the source (every import statement, the lazy ones inside
functions included, so a late import cannot hide a dependency; the graph is
tools/import_graph.py's, its picture docs/layout.svg):

- planning/ never imports the vehicle side (gcs) or the synthetic world (simworld); simworld
  never imports gcs;
- planning's folders import only the folders before them in the data flow (:data:`FLOW`);
- the plan contract (planning/plan_file.py) imports nothing above the foundation;
- the CLI is a leaf: nothing of ours outside gcs/cli/ imports it (the app calls gcs.workflow);
- the synthetic world stays out of the product: only the simulator and the commands that
  render simulated photos or score against the truth import simworld;
- no import loop, between modules or between folders.
"""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
G = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(G)

# planning's folders in the order the data flows; each may import only those before it.
FLOW = ("planning (foundation)", "planning/photogrammetry", "planning/proxy",
        "planning/semantics", "planning/airspace", "planning/viewpoints", "planning/tour",
        "planning/plan", "planning/pipeline")
FOUNDATION = {"planning.errors", "planning.tolerances", "planning.geodesy", "planning.labels",
              "planning.camera", "planning.io_util", "planning.config", "planning"}
# Where gcs may import simworld: the simulator, and the commands that render simulated photos or
# score a flight against the true scene (lazily, inside the command).
SIMWORLD_USERS = ("gcs/sim/", "gcs/simulator.py", "gcs/cli/")


@pytest.fixture(scope="module")
def edges():
    return G.module_edges()


def _top_imports(edges, prefix: str, forbidden: set[str]) -> list[str]:
    return sorted(f"{m} imports {t}" for m, ts in edges.items()
                  if m == prefix or m.startswith(prefix + ".")
                  for t in ts if t.split(".")[0] in forbidden)


def test_planning_imports_neither_gcs_nor_the_synthetic_world(edges):
    assert _top_imports(edges, "planning", {"gcs", "simworld"}) == []


def test_the_synthetic_world_does_not_import_the_vehicle_side(edges):
    assert _top_imports(edges, "simworld", {"gcs"}) == []


def test_planning_folders_import_only_the_stages_before_them(edges):
    folders = G.folder_edges(edges)
    assert set(FLOW) == {f for f in folders if f.startswith("planning")}, \
        "a new folder in planning/: place it in FLOW and in the README's layout section"
    back = [f"{a} imports {b}" for a in FLOW for b in sorted(folders[a])
            if b in FLOW and FLOW.index(b) >= FLOW.index(a)]
    assert back == []


def test_the_plan_contract_imports_only_the_foundation(edges):
    assert sorted(edges["planning.plan_file"] - FOUNDATION) == []


def test_only_the_cli_imports_the_cli(edges):
    outside = sorted(f"{m} imports {t}" for m, ts in edges.items()
                     if not (m == "gcs.cli" or m.startswith("gcs.cli."))
                     for t in ts if t == "gcs.cli" or t.startswith("gcs.cli."))
    assert outside == []


def test_the_product_does_not_import_the_synthetic_world(edges):
    mods = G.modules()
    bad = []
    for m, ts in edges.items():
        rel = mods[m][0].relative_to(ROOT).as_posix()
        if m.startswith("gcs") and not rel.startswith(SIMWORLD_USERS):
            bad += [f"{rel} imports {t}" for t in sorted(ts) if t.startswith("simworld")]
    assert bad == []


def test_no_import_loop_between_modules_or_folders(edges):
    assert G.cycles(edges) == []
    assert G.cycles(G.folder_edges(edges)) == []


def test_the_graph_sees_lazy_and_relative_imports_and_finds_a_loop(tmp_path):
    pkg = tmp_path / "planning"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from .sub import b\n")
    (pkg / "sub" / "b.py").write_text("from .. import a\nimport gcs.link\n")
    edges = G.module_edges(tmp_path, ("planning",))
    assert edges["planning.a"] == {"planning.sub.b"}
    assert edges["planning.sub.b"] == {"planning.a"}          # gcs is not ours here
    assert G.cycles(edges) == [["planning.a", "planning.sub.b"]]


def test_every_import_of_ours_names_a_module_that_exists(tmp_path):
    # A lazy import left behind by a move fails only when its function runs (it did: the
    # labelled-XYZ import of `gcs import-proxy` after planning/scene/ became planning/proxy/).
    assert G.dangling() == []
    pkg = tmp_path / "planning"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("X = 1\n")
    (pkg / "a.py").write_text("from . import X\n\ndef f():\n    from .gone import g\n")
    assert G.dangling(tmp_path, ("planning",)) == [("planning.a", "planning.gone")]
