from __future__ import annotations

import html
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from crashviz.analysis.report import (
    assumptions,
    figure_avoided_by_family,
    figure_delta_v_cdf,
    figure_sensitivity,
    figure_sweep,
    render_html,
    save_figure,
)
from crashviz.analysis.study.metrics import (
    SensitivityPoint,
    effectivity,
    pair_situations,
    sensitivity,
)
from crashviz.analysis.study.simulation import nominal_parameters
from crashviz.core.units import KMH

POINTS = [
    SensitivityPoint("a", 1, "full", 0.2, 10.0, 9.0, False),
    SensitivityPoint("a", 2, "full", 0.2, 5.0, 6.0, False),
    SensitivityPoint("b", 1, "sliding", 0.4, 8.0, 1.0, True),
    SensitivityPoint("b", 2, "sliding", 0.4, 1.0, 2.0, True),
]


def _offsets(ax) -> list[float]:
    """Scatter points of an axes, sorted and flattened (x0, y0, x1, y1, ...): pytest.approx
    compares flat sequences in every pytest version (9.2 rejects nested ones)."""
    pts = sorted(tuple(map(float, p)) for c in ax.collections for p in c.get_offsets())
    return [v for p in pts for v in p]


def _flat(pairs) -> list[float]:
    return [float(v) for p in sorted(pairs) for v in p]


def test_fig6_puts_each_case_and_vehicle_in_its_panel():
    fig = figure_sensitivity(POINTS)
    full, sliding = fig.axes
    assert _offsets(full) == pytest.approx(_flat([(0.2, 1.0 / KMH), (0.2, 1.0 / KMH)]))
    assert _offsets(sliding) == pytest.approx(_flat([(0.4, 7.0 / KMH), (0.4, 1.0 / KMH)]))
    assert "full" in full.get_title() and "sliding" in sliding.get_title()


def _rows():
    def r(case, system, hit, dv=(None, None), family="tap"):
        return {"variant": "nominal", "case_id": case, "family": family, "system": system, "collision": hit,
                "sliding": False if hit else None, "delta_v_1": dv[0], "delta_v_2": dv[1]}  # fmt: skip

    return [
        r("a", "baseline", True, (10.0, 6.0)),
        r("a", "cms-1", False),
        r("a", "cms-2", True, (4.0, 2.0)),
        r("b", "baseline", True, (5.0, 3.0), "scp"),
        r("b", "cms-1", False, family="scp"),
        r("b", "cms-2", False, family="scp"),
    ]


def test_delta_v_cdf_ends_at_one_and_starts_from_the_data():
    fig = figure_delta_v_cdf(pair_situations(_rows()))
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2
    base, system = lines
    assert base.get_ydata()[-1] == 1.0 and system.get_ydata()[-1] == 1.0
    # baseline vehicles: 10, 6 (twice, once per situation) and 5, 3 (twice) -> 8 samples in km/h
    xb = np.asarray(base.get_xdata())[1:-1]
    assert sorted(xb * KMH) == pytest.approx(sorted([10, 6, 10, 6, 5, 3, 5, 3]))


def test_avoided_share_bars_match_the_metrics():
    eff = effectivity(pair_situations(_rows()))
    fig = figure_avoided_by_family(eff.by_family)
    heights = {
        t.get_text(): p.get_height()
        for t, p in zip(fig.axes[0].get_xticklabels(), fig.axes[0].patches, strict=True)
    }
    assert heights == pytest.approx({"scp": 100.0, "tap": 50.0})


def test_save_figure_writes_png_and_svg(tmp_path):
    svg = save_figure(figure_sensitivity(POINTS), tmp_path, "f")
    assert svg.startswith("<svg")
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "f.svg").read_text().endswith("</svg>\n")
    # deterministic output: the same figure gives the same SVG (reproducible reports)
    assert save_figure(figure_sensitivity(POINTS), tmp_path, "f") == svg


def _summary(sweep=None):
    eff = effectivity(pair_situations(_rows())).to_dict()
    s = {
        "cases": 2,
        "situations": 4,
        "runs": 6,
        "effectivity": eff,
        "sensitivity": sensitivity(POINTS),
        "parameters": nominal_parameters(),
    }
    if sweep:
        s["sweep"] = sweep
    return s


def test_html_is_self_contained_and_shows_the_numbers_and_assumptions():
    s = _summary()
    # cells are text: render_html escapes them (only Markup passes as HTML)
    rows = [["<b>evil</b>", "tap", "1/2", "avoided", "avoided"]]
    page = render_html(
        s,
        figures={"sensitivity": "<svg id='x'></svg>"},
        case_rows=rows,
        assumptions=assumptions(s["parameters"]),
    )
    assert not re.search(r"""(src|href)=["'](?!#)""", page)
    assert "<svg id='x'></svg>" in page and "<b>evil" not in page
    assert "<td>&lt;b&gt;evil&lt;/b&gt;</td>" in page
    e = s["effectivity"]
    assert f"{e['avoided']} of {e['collisions']}" in page
    assert f"{e['mean_delta_v_kmh']['baseline']:.1f}" in page
    assert f"{s['sensitivity']['sliding']['max_abs_delta_v_dev_kmh']:.2f}" in page
    for term in ("TTC definition", "Brake model", "POI and contact plane rule", "round-robin"):
        assert term in page
    p = s["parameters"]["cms"]
    assert f"TTC &lt; {p['ttc_threshold']:.2f} s" in page and f"{p['lag']:.2f} s" in page


def test_sweep_section_and_figure():
    sweep = [
        {"variant": f"v{i:05d}", "params": {"ttc_threshold": t, "seed": 1},
         "effectivity": {"avoided": i, "collisions": 4, "mean_delta_v_kmh": {"baseline": 20.0, "system_incl_avoided": 5.0}, "reduction_pct": 75.0 - i}}
        for i, t in enumerate((1.0, 1.5, 2.0))
    ]  # fmt: skip
    fig = figure_sweep(sweep)
    assert fig is not None and len(fig.axes) == 1 and fig.axes[0].get_xlabel() == "ttc_threshold"
    assert _offsets(fig.axes[0]) == pytest.approx(_flat([(1.0, 75.0), (1.5, 74.0), (2.0, 73.0)]))
    page = render_html(_summary(sweep), figures={}, case_rows=[], assumptions=[])
    assert "Parameter sweep" in page and "v00002" in page
    assert figure_sweep([]) is None


HOSTILE_TITLE = "<script>alert(1)</script><img src=x onerror=alert(2)>"
HOSTILE_DESCRIPTION = "ends the cell early </td></table><script>alert(3)</script>"


class _Elements(HTMLParser):
    """Element names, attribute values and text of a page, as a browser would parse them."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.attrs: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [v or "" for _, v in attrs]

    def handle_data(self, data):
        self.text.append(data)


def test_case_text_reaches_the_report_only_as_text(tmp_path):
    """A study on an id-safe copy of a library case whose title and description are markup:
    report.html holds them as text (escaped), never as elements."""
    import msgspec

    from crashviz.analysis.report import write_report
    from crashviz.analysis.study import run_study
    from crashviz.case.schema import default_case_path, load_case, save_case

    case = load_case(default_case_path())
    hostile = msgspec.structs.replace(
        case, id="xss_probe", title=HOSTILE_TITLE, description=HOSTILE_DESCRIPTION
    )
    src = tmp_path / "cases" / "xss_probe.toml"
    src.parent.mkdir()
    save_case(hostile, src)
    out = tmp_path / "out <b>dir</b>"
    run_study([src], out, workers=1, progress=False, report=write_report)
    page = (out / "report.html").read_text(encoding="utf-8")

    for raw in ("<script", "<img", "</td></table>", "<b>dir"):
        assert raw not in page
    assert html.escape(HOSTILE_TITLE, quote=True) in page  # the title is there, escaped
    parsed = _Elements()
    parsed.feed(page)
    assert "script" not in parsed.tags and "img" not in parsed.tags
    # as a browser reads it: the title is the tooltip text of the case cell, verbatim
    assert HOSTILE_TITLE in parsed.attrs
    assert "xss_probe" in "".join(parsed.text)


STUDY_CASE = "15_scp_farside_obstructed_slide_manual"


def _study_report(out, *systems_arg: str) -> tuple[str, dict]:
    import json

    from crashviz.cli.main import main

    code = main(["study", STUDY_CASE, "--out", str(out), "--workers", "1", "--no-progress",
                 *systems_arg])  # fmt: skip
    assert code == 0
    return (out / "report.html").read_text(encoding="utf-8"), json.loads(
        (out / "summary.json").read_text()
    )


def _rows_of(page: str, heading: str) -> list[list[str]]:
    """Body cells of the first table after ``heading`` (as text)."""
    table = page[page.index(heading) :].split("<tbody>", 1)[1].split("</tbody>", 1)[0]
    return [re.findall(r"<td>(.*?)</td>", tr) for tr in table.split("</tr>") if tr]


def test_a_study_with_the_fcw_reports_it_by_system_and_per_case(tmp_path):
    page, s = _study_report(tmp_path / "fcw", "--systems", "baseline,cms-1,cms-2,fcw-1,fcw-2")
    # the labels come from the registry: FCW columns in the case table, next to the CMS ones
    head = re.findall(r"<th>(.*?)</th>", page[page.index("<h2>Cases</h2>") :].split("</thead>")[0])
    assert head[3:] == [
        "CMS in vehicle 1",
        "CMS in vehicle 2",
        "FCW in vehicle 1",
        "FCW in vehicle 2",
    ]
    assert "Effectivity by system" in page
    rows = {r[0]: r[1:] for r in _rows_of(page, "<h2>Effectivity by system</h2>")}
    assert list(rows) == ["CMS in vehicle 1 and in vehicle 2", "FCW in vehicle 1 and in vehicle 2"]
    for fam, label in (("cms", "CMS"), ("fcw", "FCW")):
        e = s["effectivity_by_family"][fam]
        m = e["mean_delta_v_kmh"]
        assert rows[f"{label} in vehicle 1 and in vehicle 2"] == [
            f"{e['avoided']} of {e['collisions']}",
            *(f"{m[k]:.1f}" for k in ("baseline", "system_incl_avoided", "system_excl_avoided")),
            f"{e['reduction_pct']:.1f}",
        ]
    # the headline stays the paper's CMS: its family row repeats the headline numbers
    # (the bootstrap intervals are computed for the headline only)
    headline = {k: v for k, v in s["effectivity"].items() if k != "ci95"}
    assert s["effectivity_by_family"]["cms"] == headline
    assert "four situations (CMS in vehicle 1, CMS in vehicle 2, FCW in vehicle 1, FCW in" in page


def test_the_default_study_has_no_by_system_section(tmp_path):
    page, s = _study_report(tmp_path / "default")
    assert "effectivity_by_family" not in s and s["systems"] == ["baseline", "cms-1", "cms-2"]
    assert "Effectivity by system" not in page and "<th>FCW in vehicle 1</th>" not in page
    head = re.findall(r"<th>(.*?)</th>", page[page.index("<h2>Cases</h2>") :].split("</thead>")[0])
    assert head[3:] == ["CMS in vehicle 1", "CMS in vehicle 2"]
    assert "<th>CMS in</th>" in page  # the per-vehicle split of the headline, as before


# --- the report's prose ---------------------------------------------------------------------------

# An immediate repeat ("the the"), or a word of four letters or more repeated after one other word
# ("within uniform within", the typo this guards against) unless that word joins the two ("velocity
# and velocity direction", "step by step").
DOUBLED = re.compile(r"\b(\w+)\s+\1\b|\b([A-Za-z]{4,})\s+(\w+)\s+\2\b", re.I)
JOINING = {"and", "or", "nor", "by", "to", "for", "after", "over", "vs", "versus", "than"}


def doubled_words(text: str) -> list[str]:
    return [
        m.group(0)
        for m in DOUBLED.finditer(text)
        if m.group(1) or (m.group(3) or "").lower() not in JOINING
    ]


def _page_text(page: str) -> list[str]:
    """The text of each element of a page, as a browser shows it (figures and styles left out)."""
    parser = _Elements()
    parser.feed(page)
    return [" ".join(t.split()) for t in parser.text if t.strip()]


def test_the_doubled_word_check_finds_doubled_words():
    assert doubled_words("planes within uniform within +-15 deg") == ["within uniform within"]
    assert doubled_words("the the rule") == ["the the"]
    for ok in ("CMS in vehicle 1 and in vehicle 2", "constant velocity and velocity direction",
               "5-95 % delta-v range", "1 of 2 of them"):  # fmt: skip
        assert doubled_words(ok) == [], ok


def test_the_report_text_has_no_doubled_words():
    """Every section a study can have (POI uncertainty over a full and a sliding case, clearance,
    sweep, validation, assumptions): no word doubled in what the reader sees."""
    from crashviz.analysis.report import render_html
    from crashviz.analysis.study.uncertainty import poi_uncertainty
    from crashviz.analysis.validation import run_validation
    from crashviz.case.schema import load_case
    from crashviz.core.resources import library_dir

    cases = [
        load_case(library_dir() / f"{c}.toml")
        for c in ("15_scp_farside_obstructed_slide_manual", "08_tap_full_geometric")
    ]
    sweep = [
        {"variant": "v00000", "params": {"ttc_threshold": 1.5},
         "effectivity": {"avoided": 1, "collisions": 2, "mean_delta_v_kmh": {"baseline": 20.0, "system_incl_avoided": 5.0}, "reduction_pct": 75.0}}
    ]  # fmt: skip
    s = _summary(sweep)
    s["poi_uncertainty"] = poi_uncertainty(cases, samples=50)
    assert s["poi_uncertainty"]["full"]["cases"] and s["poi_uncertainty"]["sliding"]["cases"]
    s["clearance"] = {"margin_m": 0.05, "avoided": [
        {"case_id": "a", "system": "cms-1", "min_clearance_m": 0.01, "near_miss": True}]}  # fmt: skip
    page = render_html(
        s,
        figures={},
        case_rows=[["a", "tap", "1/2", "avoided", "avoided"]],
        assumptions=assumptions(s["parameters"]),
        validation=run_validation(),
    )
    text = _page_text(page)
    assert any("uniform within" in t for t in text)  # the sentence of the typo is there
    assert [d for t in text for d in doubled_words(t)] == []


# --- file modes ---------------------------------------------------------------------------------


@pytest.fixture
def umask():
    """Set the process umask for a test (``umask(0o022)``) and restore it afterwards."""
    import os

    old = os.umask(0o022)
    os.umask(old)
    yield lambda mask: os.umask(mask)
    os.umask(old)


def test_study_outputs_follow_the_umask(tmp_path, umask):
    """summary.json, report.html, the figures and the run tables get 0o666 less the umask like any
    other new file (they are written atomically through a temporary file, which mkstemp makes
    0o600), and the folders 0o777 less it."""
    import stat

    from crashviz.analysis.report import write_report
    from crashviz.analysis.study import run_study
    from crashviz.case.schema import default_case_path

    umask(0o022)
    out = tmp_path / "out"
    run_study([default_case_path()], out, workers=1, progress=False, report=write_report,
              tables=["csv", "jsonl"], poi_samples=20, bootstrap=20)  # fmt: skip
    modes = {
        str(p.relative_to(out)): stat.S_IMODE(p.stat().st_mode) for p in sorted(out.rglob("*"))
    }
    for name in ("summary.json", "report.html", "runs.csv", "runs.jsonl",
                 "figures/delta_v_cdf.png", "figures/delta_v_cdf.svg"):  # fmt: skip
        assert modes.get(name) == 0o644, (name, oct(modes.get(name, 0)))
    assert {
        n: oct(m) for n, m in modes.items() if m != (0o755 if (out / n).is_dir() else 0o644)
    } == {}


@pytest.mark.parametrize("mask", [0o002, 0o027, 0o077])
def test_atomic_writes_follow_the_umask(tmp_path, umask, mask):
    import stat

    from crashviz.analysis.study.store import current_umask, write_atomic

    umask(mask)
    assert current_umask() == mask
    write_atomic(tmp_path / "f.txt", "x")
    assert stat.S_IMODE((tmp_path / "f.txt").stat().st_mode) == 0o666 & ~mask
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]  # no temporary left behind
