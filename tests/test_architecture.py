"""The import rules of docs/architecture.md hold, and its picture is the current graph."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def graph():
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "scripts" / "import_graph.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_tree_keeps_the_import_rules(graph):
    _, problems = graph.analyse()
    assert problems == []


def test_the_picture_in_the_docs_is_the_current_graph(graph):
    packages, _ = graph.analyse()
    doc = (ROOT / "docs" / "architecture.md").read_text()
    assert graph.mermaid(packages) in doc, "run: python scripts/import_graph.py --write docs/architecture.md"


def write(root: Path, name: str, text: str = "") -> None:
    path = root / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_a_forbidden_import_a_layer_upwards_and_a_cycle_are_each_reported(graph, tmp_path):
    for package in ("core_model", "core_model/model", "core_model/data", "drawing",
                    "recordings", "viewer"):
        write(tmp_path, f"{package}/__init__.py")
    write(tmp_path, "core_model/model/net.py", "def f():\n    from ..data import scene\n")
    write(tmp_path, "core_model/data/scene.py", "from ..model.net import f\n")
    write(tmp_path, "recordings/record.py", "from viewer.render import heatmap\n")
    write(tmp_path, "viewer/render.py", "import recordings.record\n")
    _, problems = graph.analyse(tmp_path)
    text = "\n".join(problems)
    assert "recordings.record imports viewer.render: recordings may not import viewer" in text
    assert "core_model.model may not import core_model.data" in text
    assert "import cycle between modules: core_model.data.scene, core_model.model.net" in text
    assert "import cycle between packages: recordings, viewer" in text


def test_a_clean_tree_has_no_problems(graph, tmp_path):
    for package in ("core_model", "core_model/model", "core_model/data", "recordings", "viewer"):
        write(tmp_path, f"{package}/__init__.py")
    write(tmp_path, "core_model/data/scene.py", "from ..model import config\n")
    write(tmp_path, "core_model/model/config.py")
    write(tmp_path, "viewer/app.py", "from core_model.data.scene import x\nimport recordings\n")
    packages, problems = graph.analyse(tmp_path)
    assert problems == []
    assert packages["viewer"] == {"core_model.data", "recordings"}


def test_the_readme_tree_lists_every_package_and_folder():
    readme = (ROOT / "README.md").read_text()
    tree = readme.split("```text\n", 1)[1].split("```", 1)[0]
    top = {line.split("/")[0] for line in tree.splitlines() if line and not line.startswith(" ")}
    inner = {line.split()[0].rstrip("/") for line in tree.splitlines() if line.startswith("  ")}
    folders = {p.name for p in ROOT.iterdir() if p.is_dir() and any(p.glob("*.py"))
               and p.name not in {"docs"}}
    assert top == folders
    assert inner == {p.name for p in (ROOT / "core_model").iterdir()
                     if (p / "__init__.py").is_file() or p.name == "demo_model"}
