"""The documentation keeps up with the code: every module of ``fcn_common``, ``fcn_env`` and
``fcn_gnn`` is named in ``docs/architecture.md``, every relative link of ``README.md``,
``docs/**/*.md`` and ``results/README.md`` points to a file that exists, every committed study
row names a model folder that exists (repository-relative), and the simulator's benchmark pages
are what their generator writes from the committed data.

A module is named when its path inside the package (``state.py``, or ``sample/cache.py`` for a
subpackage) appears in backticks in the package's section of architecture.md (the text after
the heading ``## fcn_common``, ``## fcn_env`` or ``## fcn_gnn`` up to the next ``## ``
heading).  Package markers (``__init__.py``) are not required; ``__main__.py`` (a command
line) is.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fcn_common", "fcn_env", "fcn_gnn")
LINK = re.compile(r"\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def modules(package: str) -> list[str]:
    """Paths of the package's modules relative to the package, ``__init__.py`` left out."""
    base = ROOT / package
    return sorted(p.relative_to(base).as_posix() for p in base.rglob("*.py")
                  if p.name != "__init__.py" and "__pycache__" not in p.parts)


def section(text: str, package: str) -> str:
    """The part of ``text`` under the level-2 heading that starts with ``package``."""
    m = re.search(rf"^## {package}\b.*?(?=^## |\Z)", text, re.S | re.M)
    assert m, f"docs/architecture.md has no section '## {package}'"
    return m.group(0)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_module_is_named_in_architecture_md(package):
    text = section((ROOT / "docs" / "architecture.md").read_text(), package)
    named = set(re.findall(r"`([^`]+)`", text))
    missing = [m for m in modules(package)
               if not any(n == m or n.endswith("/" + m) for n in named)]
    assert not missing, (f"modules of {package} not named in docs/architecture.md "
                         f"(section '## {package}'): {missing}")


def doc_pages() -> list[Path]:
    return [ROOT / "README.md", ROOT / "results" / "README.md",
            *sorted((ROOT / "docs").rglob("*.md"))]


def relative_links(page: Path) -> list[str]:
    """Targets of the Markdown links and images of ``page`` that are not URLs or anchors,
    outside fenced code blocks, without their ``#anchor``."""
    text = FENCE.sub("", page.read_text())
    out = []
    for target in LINK.findall(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue
        out.append(target.split("#")[0])
    return out


def test_every_relative_link_points_to_a_file():
    broken = [f"{page.relative_to(ROOT)}: {t}" for page in doc_pages()
              for t in relative_links(page) if not (page.parent / t).exists()]
    assert not broken, broken


def test_every_committed_row_names_a_model_folder_of_the_repository():
    """``model_dir`` of the committed summaries is relative to the repository root and the
    folder is committed (rows once carried the path of the sitting that scored them)."""
    import json

    bad, seen = [], 0
    for f in sorted((ROOT / "results").glob("*/summary.json")):
        for r in json.loads(f.read_text()):
            md = r.get("model_dir")
            if md is None:
                continue
            seen += 1
            if Path(md).is_absolute() or not (ROOT / md / "model.json").is_file():
                bad.append(f"{f.relative_to(ROOT)}: {md}")
    assert seen > 100 and not bad, bad


def test_the_link_check_sees_links():
    """The check reads links at all (a regression guard on the pattern): the README links the
    docs index and the index links the benchmark pages."""
    assert "docs/index.md" in relative_links(ROOT / "README.md")
    assert "benchmarks/index.md" in relative_links(ROOT / "docs" / "index.md")


def test_the_simulator_benchmark_pages_are_what_the_report_writes(tmp_path, monkeypatch):
    """``python scripts/bench/bench_sim.py report`` run on the committed ``docs/bench/`` data
    writes exactly the committed pages ``docs/benchmarks/simulator*.md``: one page per
    benchmark and their index, none missing, none stale, each linked from the index (the
    plots go to ``tmp_path``; nothing is measured)."""
    monkeypatch.syspath_prepend(str(ROOT / "scripts" / "bench"))
    import bench_sim  # (scripts/bench, on the path from here on)
    import bench_sim_pages
    import bench_sim_report

    monkeypatch.setattr(bench_sim_report, "DOCS", tmp_path)
    monkeypatch.setattr(bench_sim_report, "INDEX", tmp_path / "simulator.md")
    monkeypatch.setattr(bench_sim_pages, "FIG", tmp_path / "figures")
    bench_sim_report.write_report(bench_sim.SCALING_VARIANTS)
    docs = ROOT / "docs" / "benchmarks"
    written = sorted(p.name for p in tmp_path.glob("simulator*.md"))
    assert written == sorted(p.name for p in docs.glob("simulator*.md"))
    assert len(written) > 10
    stale = [n for n in written if (tmp_path / n).read_text() != (docs / n).read_text()]
    assert not stale, f"run python scripts/bench/bench_sim.py report: {stale} differ"
    assert set(relative_links(docs / "simulator.md")) >= set(written) - {"simulator.md"}
