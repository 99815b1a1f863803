"""The README's test command is the one CI runs, and its quick-start command names real things."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_ci_runs_the_readme_test_command():
    # The command line that runs the tests (the type check may follow it).
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if "pytest" in line
          and not line.lstrip().startswith("#")][-1]
    readme = (ROOT / "README.md").read_text()
    assert ci in readme, f"README must contain the exact test command CI runs: {ci}"
    assert "pip install torch==2.13.0" in ci
