"""The spec parser raises nothing raw: any malformed spec is one PerturbationError that
names the entry and the field. A hypothesis fuzzer over specs, and the corpus of specs
that once crashed (an outside audit's four, then the fuzzer's finds)."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vio_gym.errors import PerturbationError
from vio_gym.wrappers import PERTURBATIONS, perturb
from vio_gym.wrappers.spec import arguments_of
from vio_gym.wrappers.testing import tiny_env, truth_action

NAMES = sorted(PERTURBATIONS)

#: Specs that raised a raw TypeError/OverflowError/ValueError, and the field each must name.
CORPUS = [
    # the audit's four
    ([{"PrincipalPointError": {"unit": 0, "offset": 0.0}}], "[0] PrincipalPointError.unit"),
    ([{"TimeOffset": {"unit": ["deg"], "offset": 0.0}}], "[0] TimeOffset.unit"),
    ([{"name": "ImuBias", "sensor": ["accel"], "magnitude": "0.1 m/s^2"}], "[0] ImuBias.sensor"),
    ([{"name": "ExtrinsicRotationError", "angle": 1, "axis": [[1, 0, 0]]}], "[0] ExtrinsicRotationError.axis"),
    # the fuzzer's
    ([{"ExtrinsicRotationError": {"mode": [], "unit": [545], "angle": None}}], "[0] ExtrinsicRotationError.unit"),
    ([{"name": "TimeOffset", "unit": -0.05, "target": [], "offset": []}], "[0] TimeOffset.unit"),
    ([{"name": "ImuBias", "magnitude": 10**400}], "[0] ImuBias.magnitude"),
    ([{"name": "ImuNoise", "x": 10**400}], "[0] ImuNoise.x"),
    ([{"name": "ImuBias", "axis": [True, False, False]}], "[0] ImuBias.axis"),
    ([{"name": "ImuBias", "axis": ["1", "0", "0"]}], "[0] ImuBias.axis"),
    ([{"name": "ImuBias", "axis": {"x": 1}}], "[0] ImuBias.axis"),
    ([{"name": "ImuNoise", "sensor": {"a": 1}, "nominal": "1 m/s^2/sqrt(Hz)"}], "[0] ImuNoise.sensor"),
    ([{"name": "Occlusion", 3: 0.2}], "[0] Occlusion.3"),
    ([{"name": "Occlusion", "rate": "1e400 %"}], "[0] Occlusion.rate"),
    ([{"name": "Occlusion", "rate": "nan %"}], "[0] Occlusion.rate"),
    ([{"name": "FocalLengthError", "scale": 1.1}, {"name": "FocalLengthError", "scale": 0.9, "cameras": [7]}],
     "[1] FocalLengthError.cameras"),
    ([{"name": ["ImuBias"]}], "[0] name"),
    ([{"ImuBias": [1, 2]}], "[0] ImuBias"),
]


@pytest.mark.parametrize(("spec", "field"), CORPUS, ids=[str(i) for i in range(len(CORPUS))])
def test_each_crashing_spec_is_one_perturbation_error_naming_entry_and_field(spec, field):
    with pytest.raises(PerturbationError) as info:
        env = perturb(tiny_env(frames=3, width=16, height=12), spec)
        env.reset(seed=0)
    assert info.value.field == field, str(info.value)
    assert str(info.value).startswith(field + ": ")


def test_a_spec_path_that_cannot_be_read_is_a_perturbation_error():
    with pytest.raises(PerturbationError, match="cannot read spec"):
        perturb(tiny_env(), "bad\x00path.yaml")


# -- the fuzzer ------------------------------------------------------------------------
_WORDS = st.sampled_from([
    "seed", "random", "x", "-y", "u", "all", "black", "noise", "textured", "person", "box", "accel",
    "gyro", "measurement", "belief", "rig", "camera", "deg", "rad", "%", "cm", "mm", "s", "ms", "px",
    "m/s^2", "rad/s", "deg/s", "5 mm", "30 %", "1e400 cm", "nan %", "inf deg", "-0 s", "1e-400 m",
    "2 deg", "0x10", "", " ", "1 2", "1e5 %", "DN", "factor", "1 m/s^2/sqrt(Hz)", "+5", ".5 cm", "-",
])
_NUMBERS = st.one_of(st.integers(-3, 3), st.floats(-2.0, 2.0), st.floats(allow_nan=True, allow_infinity=True),
                     st.integers(-(10**400), 10**400))
_SCALARS = st.one_of(st.none(), st.booleans(), _NUMBERS, st.text(max_size=6), _WORDS)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.one_of(_WORDS, st.text(max_size=3), st.integers()), inner, max_size=3)),
    max_leaves=8,
)


def _own_entry(name: str) -> st.SearchStrategy[dict]:
    args = st.dictionaries(st.sampled_from(arguments_of(name) + ["unit", "target"]), _VALUES, max_size=4)
    return args.map(lambda a: {"name": name, **a})


_ENTRY = st.one_of(
    st.sampled_from(NAMES).flatmap(_own_entry),  # a real perturbation, its own arguments
    st.sampled_from(NAMES).flatmap(_own_entry).map(lambda e: {e.pop("name"): e}),  # one-key form
    st.builds(lambda n, a: {"name": n, **a}, st.one_of(st.sampled_from(NAMES), _VALUES),
              st.dictionaries(st.one_of(st.text(max_size=4), st.integers()), _VALUES, max_size=3)),
    st.sampled_from(NAMES),
    _VALUES,
)
SPECS = st.one_of(st.lists(_ENTRY, max_size=3),
                  st.dictionaries(st.sampled_from(NAMES), st.one_of(_VALUES, st.dictionaries(
                      st.text(max_size=8), _VALUES, max_size=3)), max_size=2),
                  _NUMBERS)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(SPECS)
def test_fuzzed_specs_build_and_step_or_raise_one_perturbation_error(spec):
    try:
        env = perturb(tiny_env(frames=3, width=16, height=12), spec)
        obs, _ = env.reset(seed=0)
        env.step(truth_action(env, float(obs["t"])))
    except PerturbationError as exc:
        assert isinstance(str(exc), str) and exc.message
        if isinstance(spec, (list, dict)) and spec:
            assert exc.field is not None and exc.field.startswith("["), str(exc)
