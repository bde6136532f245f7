"""The README and the documentation pages against the repository they describe."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("*.py", "*.md", "*.toml", "*.yml", "*.txt", "*.js", "*.html")
#: Rows of a results table, as `report.markdown_tables` labels them.
RESULT_ROW = re.compile(r"^\| (\*paper: .*|\w+ \((dynamic|kinematic), .*)\|$")


def _repo_files():
    for pattern in SOURCES:
        for path in ROOT.rglob(pattern):
            parts = path.relative_to(ROOT).parts
            if not any(p.startswith(".") or p.endswith(".egg-info") or p in ("site", "runs")
                       for p in parts):
                yield path


def test_no_reference_to_the_internal_spec():
    """Code and docs cite the paper or a docs page, never a document users do not have."""
    cited = [f"{path.relative_to(ROOT)}:{n}"
             for path in _repo_files() if path.name != "test_docs.py"
             for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
             if re.search(r"\bSPEC\b", line)]
    assert cited == []


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 120


def test_ci_runs_the_readme_install_and_test_commands():
    readme = (ROOT / "README.md").read_text()
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.lstrip().startswith("#")]
    test_command = "python -m pytest -q"
    assert re.search(rf"^{re.escape(test_command)}\s+#", readme, re.M)
    assert ci[-1] == test_command
    install = next(line for line in ci if "pip install" in line)
    extras = re.search(r'-e "\.\[([\w,]+)\]"', install).group(1)
    assert 'pip install -c constraints.txt -e ".[' + extras + ']"' in readme
    assert "docs" in extras.split(",")
    assert any("mkdocs build --strict" in line for line in ci)


def test_result_rows_in_the_docs_are_those_of_the_results_files():
    """Every results-table row a docs page copies is in the generated tables verbatim (the
    Markdown files under results/: ``scr-mj paper-tables``, ``scr-mj evaluate --markdown``),
    so a regenerated table cannot leave a stale copy in the docs."""
    generated = sorted((ROOT / "results").rglob("*.md"))
    assert {"paper_tables.md", "orca.md"} <= {path.name for path in generated}
    tables = "\n".join(path.read_text() for path in generated)
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    copied = [(page.name, line) for page in pages
              for line in page.read_text().splitlines() if RESULT_ROW.match(line)]
    assert len(copied) >= 20
    assert [row for row in copied if row[1] not in tables] == []
