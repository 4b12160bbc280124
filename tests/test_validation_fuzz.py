"""A fixed slice of the malformed-input fuzz (``tests/scenario_fuzz.py``; the whole of it
is ``bench/bench_fuzz.py``): mutations of the bundled scenarios through ``vio-gym sweep``
and bad command lines of ``sweep`` and ``search``, each refused in one line naming the
file or flag with nothing written, or accepted and valid."""

from __future__ import annotations

import pytest
import scenario_fuzz as F

#: the slice: every kind of mutation of the bundled scenarios before any twice
MUTATIONS = F.select(F.all_mutations(), 40, seed=7)
#: the command lines of the verbs this suite owns the validation of, every 3rd
CLI = [c for c in F.cli_cases() if c[0][0] in ("sweep", "search")][::3]


def test_the_slice_covers_every_bundled_scenario_and_the_hard_kinds():
    bases = {m.base for m in MUTATIONS}
    assert bases == {name for name, _ in F.bundled()}
    kinds = {m.kind.split("=")[0] for m in MUTATIONS}
    assert {"drop", "falsy", "huge", "deep-list", "duplicate-key-other"} <= kinds, kinds
    assert len(CLI) >= 25


@pytest.mark.parametrize("name", [name for name, _ in F.bundled()])
def test_every_bundled_scenario_made_runnable_validates_unmutated(name, tmp_path):
    data = dict(F.bundled())[name]
    outcome = F.judge(F.text_mutation(name, "none", "<top>", F._dump(data)), tmp_path / "m")
    assert outcome.verdict == "accepted", outcome.detail


@pytest.mark.parametrize("m", MUTATIONS, ids=[m.id[:90] for m in MUTATIONS])
def test_a_mutated_scenario_is_refused_in_one_line_or_accepted_and_valid(m, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    outcome = F.judge(m, tmp_path / "m")
    assert outcome.ok, f"{outcome.verdict}: {outcome.detail}"


def test_the_judge_sees_what_it_looks_for(tmp_path, monkeypatch):
    """The oracle itself: a traceback, a value taken as absent and a later crash are caught."""
    from vio_gym.sweep import scenario

    monkeypatch.chdir(tmp_path)
    good = F.GOOD_SCENARIO
    # a falsy value of another type: refused now; the oracle would call acceptance a defect
    m = F.text_mutation("x.yaml", "falsy=0", "sequences[0].options", good.replace("{duration: 0.5}", "0"),
                   absent=good.replace(", options: {duration: 0.5}", ""))
    assert F.judge(m, tmp_path / "a").verdict == "refused"
    monkeypatch.setattr(scenario._Checker, "optional_mapping",
                        lambda self, v, key, allowed: {} if not v else self.mapping(v, key, allowed))
    assert F.judge(m, tmp_path / "b").verdict == "accepted-but-invalid"
    # a crash inside validation is a traceback
    monkeypatch.setattr(scenario, "_seeds", lambda c, v: 1 / 0)
    assert F.judge(F.text_mutation("x.yaml", "none", "<top>", good), tmp_path / "c").verdict == "traceback"


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return F.cli_folder(tmp_path_factory.mktemp("cli"))


@pytest.mark.parametrize(("argv", "needle"), CLI, ids=[" ".join(a)[:80] for a, _ in CLI])
def test_a_bad_command_line_is_one_line_naming_the_flag_and_writes_nothing(argv, needle, folder):
    verdict, line = F.judge_cli(argv, needle, folder)
    assert verdict == "refused", f"{verdict}: {line}"
