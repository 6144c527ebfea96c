"""The tree keeps its layers and has no import cycles; an upward import or a cycle is caught."""

from __future__ import annotations

import shutil
from pathlib import Path

from layers import PACKAGES, component, cycles, layer_violations

ROOT = Path(__file__).resolve().parents[1]


def _copy_tree(dst: Path) -> Path:
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def test_the_tree_imports_only_downward() -> None:
    assert layer_violations(ROOT) == []


def test_the_tree_has_no_import_cycles() -> None:
    assert cycles(ROOT) == []


def test_components_of_modules() -> None:
    assert component("rt_core.messages") == "ground"
    assert component("rt_core.controller") == "rt_core.controller"
    assert component("rt_core.controller.rca") == "rt_core.controller"
    assert component("rt_core.controllers") == "ground"
    assert component("planner.ssta") == "planner"
    assert component("deploy.cli") == "deploy"


def test_an_upward_import_fails_the_check(tmp_path: Path) -> None:
    root = _copy_tree(tmp_path)
    f = root / "rt_core" / "messages" / "codec.py"
    f.write_text(f.read_text() + "\n\ndef _late():\n    from deploy import cli\n    return cli\n")
    g = root / "planner" / "service.py"
    g.write_text(g.read_text() + "\nimport simhost.host  # noqa\n")
    bad = layer_violations(root)
    assert len(bad) == 2, bad
    assert any("rt_core/messages/codec.py" in b and "deploy.cli" in b for b in bad)
    assert any("planner/service.py" in b and "simhost.host" in b for b in bad)


def test_a_type_checking_import_does_not_count(tmp_path: Path) -> None:
    root = _copy_tree(tmp_path)
    f = root / "rt_core" / "messages" / "codec.py"
    f.write_text(
        f.read_text()
        + "\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import deploy.cli\n"
    )
    assert layer_violations(root) == []


def test_a_cycle_fails_the_check(tmp_path: Path) -> None:
    root = _copy_tree(tmp_path)
    a = root / "rt_core" / "model" / "ssv_model.py"
    a.write_text(a.read_text() + "\n\ndef _c():\n    import rt_core.model.robot_model\n")
    found = cycles(root)
    assert any({"rt_core.model.ssv_model", "rt_core.model.robot_model"} <= set(c) for c in found)
