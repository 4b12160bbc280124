"""bench/RESULTS.md holds only generated, current numbers.

Each bench script writes its own section with its provenance (``bench/sections.py``); a
section measured under an older synthetic generator, texture atlas or estimator version
than the current code is stale, and so is any number quoted outside the sections.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"
#: a quoted number: digits not part of a name (ORB-SLAM3, V1_01), with a decimal part
NUMBER = re.compile(r"(?<![\w.])\d+(?:[.,]\d+)*(?![\w])")


@pytest.fixture(scope="module")
def sections():
    spec = importlib.util.spec_from_file_location("bench_sections", ROOT / "bench" / "sections.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_sections"] = mod
    spec.loader.exec_module(mod)
    return mod


def _outside_sections(sections, path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    for s in sections.read_sections(path).values():
        text = text.replace(s.text, "")
    return text


def stale_versions(sections, path: Path = RESULTS) -> dict[str, dict[str, tuple[str, str]]]:
    """Per section, ``{what: (recorded, current)}`` of every version that moved on."""
    out: dict[str, dict[str, tuple[str, str]]] = {}
    for name, s in sections.read_sections(path).items():
        recorded = s.provenance.get("versions", {})
        estimators = [k.split(":", 1)[1] for k in recorded if k.startswith("estimator:")]
        current = sections.current_versions(estimators, synthetic="synthetic_generator" in recorded)
        moved = {k: (recorded.get(k, "missing"), v) for k, v in current.items() if recorded.get(k) != v}
        if moved:
            out[name] = moved
    return out


def test_every_section_was_measured_with_the_current_versions(sections):
    found = sections.read_sections(RESULTS)
    assert found, "bench/RESULTS.md has no generated section: run `make bench`"
    assert all(s.provenance.get("versions") is not None for s in found.values())
    assert stale_versions(sections) == {}, "stale sections (run their bench again)"


def test_every_bench_script_has_its_section_and_every_section_its_script(sections):
    found = sections.read_sections(RESULTS)
    scripts = {s.provenance.get("script") for s in found.values()}
    benches = {f"bench/{p.name}" for p in (ROOT / "bench").glob("bench_*.py")}
    assert benches - scripts == set(), "benches without a section in bench/RESULTS.md"
    assert {s for s in scripts if not (ROOT / s).is_file()} == set(), "sections of missing scripts"


def test_no_number_is_quoted_outside_the_generated_sections(sections):
    loose = _outside_sections(sections, RESULTS)
    numbers = NUMBER.findall(loose)
    assert numbers == [], f"numbers outside the generated sections: {numbers[:10]}"


def test_the_staleness_check_catches_an_old_generator_and_an_old_estimator(sections, tmp_path):
    """The check itself: a section recorded under other versions is reported, naming them."""
    results = tmp_path / "RESULTS.md"
    results.write_text("# Benchmark results\n")
    sections.write_section("fresh", "## Fresh\n\nx 1\n", script=__file__, estimators=["msckf"], path=results)
    sections.write_section("old", "## Old\n\nx 2\n", script=__file__, estimators=["msckf"], path=results)
    text = results.read_text()
    msckf = sections.estimator_version("msckf")
    old = sections.read_sections(results)["old"].text
    aged = old.replace(f'"estimator:msckf": "{msckf}"', '"estimator:msckf": "0"')
    aged = re.sub(r'"synthetic_generator": "[^"]+"', '"synthetic_generator": "0"', aged)
    results.write_text(text.replace(old, aged))
    stale = stale_versions(sections, results)
    assert set(stale) == {"old"}
    assert stale["old"]["estimator:msckf"] == ("0", msckf)
    assert stale["old"]["synthetic_generator"][0] == "0"


def test_the_number_check_catches_a_hand_written_figure(sections, tmp_path):
    results = tmp_path / "RESULTS.md"
    results.write_text("# Benchmark results\n\nORB-SLAM3 reaches ~0.02 % here.\n")
    sections.write_section("s", "## S\n\n| a |\n|---|\n| 0.08 % |\n", script=__file__, path=results)
    assert NUMBER.findall(_outside_sections(sections, results)) == ["0.02"]


def test_make_bench_runs_every_bench_script():
    text = (ROOT / "Makefile").read_text()
    m = re.search(r"^BENCHES :=((?:.*\\\n)*.*)$", text, re.M)
    assert m, "Makefile has no BENCHES list"
    listed = set(m.group(1).replace("\\\n", " ").split())
    scripts = {p.stem.removeprefix("bench_") for p in (ROOT / "bench").glob("bench_*.py")}
    assert listed == scripts


def test_results_name_no_path_of_the_machine_they_were_measured_on(sections, tmp_path):
    """A bench's recorded command line names scratch files as ``<scratch>/NAME`` and the
    repository's and ``../shared``'s files relative to the repository; RESULTS.md holds no
    absolute path outside them."""
    scratch = tmp_path / "run.json"
    assert sections.portable_argument(str(scratch)) == "<scratch>/run.json"
    assert sections.portable_argument(f"--out={tmp_path}") == f"--out=<scratch>/{tmp_path.name}"
    assert sections.portable_argument(str(ROOT / "scenarios" / "demo.yaml")) == "scenarios/demo.yaml"
    assert sections.portable_argument(str(ROOT.parent / "shared" / "data")) == "../shared/data"
    assert sections.portable_argument("--seeds") == "--seeds"
    text = RESULTS.read_text(encoding="utf-8")
    assert not re.search(r"(?<![\w.])/(?:tmp|root|home|work|var)/", text)
