"""The test tree's own rules (docs/contributing.md): one folder per package, shared helpers importable by a
unique name from the folders pyproject puts on the path, and no sys.path edits in a conftest."""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent


def test_helper_module_names_are_unique_and_conftests_leave_sys_path_alone():
    """Two helper modules of one name in two path folders would shadow each other (the first on the path
    wins, so a test imports the other folder's helper); a conftest editing sys.path hides that."""
    line = re.search(r"^pythonpath = \[(.*)\]$", (ROOT / "pyproject.toml").read_text(), re.M)
    pythonpath = re.findall(r'"([^"]+)"', line.group(1)) if line else []  # no tomllib on Python 3.10
    assert pythonpath and all((ROOT / folder).is_dir() for folder in pythonpath)
    helpers = [p for p in TESTS.rglob("*.py")
               if not p.name.startswith("test_") and p.name not in ("conftest.py", "__init__.py")]
    assert any(p.stem == "_solver_cases" for p in helpers)
    repeated = sorted(name for name, n in Counter(p.stem for p in helpers).items() if n > 1)
    assert repeated == []
    for conftest in TESTS.rglob("conftest.py"):
        assert "sys.path" not in conftest.read_text(), conftest


def test_the_contributors_guide_names_every_module():
    """docs/contributing.md's tree is the map a newcomer reads: a module added (or moved) without a line there
    fails here. Exempt: the algorithm modules (one per registry name, the guide states the rule) and the
    subcommand modules (one per `cmdp` subcommand, likewise)."""
    from cmdp.algorithms import ALGORITHMS

    guide = (ROOT / "docs" / "contributing.md").read_text()
    exempt = {f"{name}.py" for name in ALGORITHMS}
    unnamed = []
    for package in ("cmdp", "tasks"):
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT)
            if path.name in ("__init__.py", "__main__.py") or rel.parts[:2] == ("cmdp", "commands"):
                continue
            if rel.parts[:2] == ("cmdp", "algorithms") and path.name in exempt:
                continue
            if package == "tasks" and len(rel.parts) > 2:  # a task family's folder is named as a whole
                if f"{rel.parts[1]}/" not in guide:
                    unnamed.append(str(rel))
                continue
            if path.name not in guide:
                unnamed.append(str(rel))
    assert unnamed == []
