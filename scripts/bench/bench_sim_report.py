"""The simulator benchmark pages: one page per benchmark in ``docs/benchmarks/simulator_*.md``
and their index ``docs/benchmarks/simulator.md``, written from the committed JSON in
``docs/bench/`` (nothing is measured here; the pages' contents are bench_sim_pages.py) and from
the hand-written sections in ``docs/bench/sections/*.md``, one page each::

    python scripts/bench/bench_sim.py report

Each page names its reproducing command and, from the ``_meta`` record of its JSON, the date
and command of its numbers.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from fcn_common.fileio import atomic_write_text

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_sim_pages
from bench_sim_pages import (  # noqa: E402
    CMD,
    DOCS,
    MACHINE,
    OLD_RULES,
    OUT,
    ROOT,
    convergence_page,
    hard_page,
    load,
    meta,
    ordering_page,
    promote,
    reference_page,
    rheology_groups,
    rheology_page,
    scaling_page,
    seeds_page,
    terms_page,
)

INDEX = DOCS / "simulator.md"


def section_page(path):
    """A hand-written section ``docs/bench/sections/NN_name.md`` as its own page (headings one
    level up); its text names the script, the date and the settings of its numbers."""
    rel = path.relative_to(ROOT).as_posix()
    return [promote(path.read_text().rstrip("\n")), "",
            f"Hand-written from the run that measured it, in `{rel}` (its text names the "
            f"command and the date); this page is written from it by `{CMD} report`.  The "
            "sections were once one page: a section 'above', 'below' or 'next' is a page listed "
            "before or after this one in [the list of simulator benchmarks](simulator.md).", ""]


def section_slug(path):
    """``05_spring_time_cap.md`` -> ``spring_time_cap`` (the page simulator_<slug>.md)."""
    return re.sub(r"^\d+[a-z]?_", "", path.stem)


# ----------------------------------------------------------------------------- writing
def shown(path):
    """``path`` relative to the repository when it is inside it (for the log)."""
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def write_page(slug, lines):
    """Write ``DOCS/simulator_<slug>.md``; its file name."""
    path = DOCS / f"simulator_{slug}.md"
    atomic_write_text(path, "\n".join(lines))
    print(f"wrote {shown(path)}")
    return path.name


def page_title(lines):
    """The page's level-1 heading (its first line)."""
    return "\n".join(lines).split("\n", 1)[0].removeprefix("# ").strip()


def page_sources(lines):
    """The JSON files (names without ``.json``) a generated page names in its footer
    (:func:`~bench_sim_pages.source_lines`)."""
    return re.findall(r"^\* `docs/bench/([^`]+)\.json`", "\n".join(lines), flags=re.M)


def commands(sources):
    """``bench_sim.py <section>`` of each source's ``_meta`` command, each once."""
    found = [" ".join(meta(n).get("command", "?").split()[:2]) for n in sources]
    return ", ".join(f"`{Path(c).name}`" for c in dict.fromkeys(found))


def named_scripts(text):
    """The benchmark scripts a hand-written section names, each once, in order."""
    found = dict.fromkeys(re.findall(r"scripts/bench/(bench_\w+\.py)", text))
    return ", ".join(f"`{f}`" for f in found) or "–"


#: (slug, what the page measures) of the generated pages, in the index's order
GENERATED = {
    "reference": "cost per strain and per step, the split of a step, the scenes around it",
    "terms": "what an unused term (rolling, critical load) costs on the reference state",
    "scaling": "ms per step against N at φ = 0.76 and 0.80 for each solver variant, and two "
               "threads",
    "ordering": "CHOLMOD's AMD against METIS nested dissection (factor entries, factorisation, "
                "solve)",
    "convergence": "position error and label agreement against CPU time, per integrator and "
                   "disp_max",
    "seeds": "η_r and Z_μ against disp_max over three independent starts",
    "rheology": "η_r, Z_μ, Z and overlaps against φ at σ/σ0 = 10 and 100",
    "hard": "near jamming, high friction, stiff springs: outcome, overlaps, cost",
}


def generated_pages(variant_order):
    """{slug: lines} of the pages whose data exist."""
    pages = {}
    if (ref := load("reference")):
        pages["reference"] = reference_page(ref)
    if (tr := load("terms")):
        pages["terms"] = terms_page(tr)
    if (sc := load("scaling")) and sc.get("format") == 2:
        pages["scaling"] = scaling_page(sc, variant_order)
    if (od := load("ordering")):
        pages["ordering"] = ordering_page(od)
    if (cv := load("convergence")):
        pages["convergence"] = convergence_page(cv)
    if (sd := load("seeds")):
        pages["seeds"] = seeds_page(sd)
    groups, names = rheology_groups()
    if groups:
        pages["rheology"] = rheology_page(groups, names)
    if (hd := load("hard")):
        pages["hard"] = hard_page(hd)
    return pages


def index_lines(rows):
    """The index page: one line per benchmark page (title and what it measures, the
    script that measured it, the data it is written from)."""
    return ["# Simulator benchmarks", "",
            MACHINE + "  Regenerate with `python scripts/bench/bench_sim.py all && "
            "python scripts/bench/bench_sim.py report` (the report alone rewrites these pages "
            "from the committed JSON in `docs/bench/`).", "",
            "**Provenance.**  Each page is only as current as its data: it names the date and "
            "command of each JSON it is written from (the JSON's `_meta`), and says so where "
            f"they were measured {OLD_RULES}.  The pages of hand-written sections (measured by other "
            "scripts) name their own settings and dates.  The current default integrates the "
            "sticking tangential springs implicitly (`springs=\"auto\"` with Euler): its speed "
            "against the explicit rules is on [Implicit springs on the reference scene]"
            "(simulator_implicit_springs_speed.md).  Converged rheology: "
            "[convergence.md](../convergence.md).", "",
            "| benchmark | measured by (script, section) | numbers from (in `docs/bench/`) |",
            "|---|---|---|", *rows, "",
            "The sampler's and the trainer's benchmarks have their own pages: "
            "[sampling.md](sampling.md), [training.md](training.md) (all pages: "
            "[index.md](index.md)).", ""]


def write_report(variant_order):
    """Every simulator benchmark page and the index ``docs/benchmarks/simulator.md``."""
    rows = []
    for slug, lines in generated_pages(variant_order).items():
        name = write_page(slug, lines)
        src = page_sources(lines)
        rows.append(f"| [{page_title(lines)}]({name}): {GENERATED[slug]} | {commands(src)} | "
                    + ", ".join(f"`{n}.json`" for n in src) + " |")
    for path in sorted((OUT / "sections").glob("*.md")):
        lines = section_page(path)
        name = write_page(section_slug(path), lines)
        rows.append(f"| [{page_title(lines)}]({name}) | {named_scripts(path.read_text())} | "
                    f"`sections/{path.name}` (hand-written) |")
    atomic_write_text(INDEX, "\n".join(index_lines(rows)))
    print(f"wrote {shown(INDEX)}")


def write_scaling_pages(variant_order):
    """Only the 'Cost against N' and ordering pages (and the scaling plot)."""
    sc = load("scaling")
    if not sc or sc.get("format") != 2:
        raise SystemExit("docs/bench/scaling.json (format 2) missing: run the scaling section")
    write_page("scaling", scaling_page(sc, variant_order))
    if (od := load("ordering")):
        write_page("ordering", ordering_page(od))
