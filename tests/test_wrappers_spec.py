"""Specs: perturb() from data, perturbation_spec() back, env.spec rebuilds, clear errors."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vio_gym  # noqa: F401  (registers the ids)
from vio_gym.errors import PerturbationError
from vio_gym.wrappers import PERTURBATIONS, load_levels, parse_spec, perturb, perturbation_spec
from vio_gym.wrappers.testing import rollout, tiny_env

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "levels" / "paper.yaml"
TINY_ID = "vio_gym_test/WrappersTiny-v0"
if TINY_ID not in gym.registry:
    gym.register(TINY_ID, entry_point="vio_gym.wrappers.testing:tiny_env")

#: one entry per perturbation, every one at a non-identity level
ALL = [
    {"name": "TimeOffset", "offset": "5 ms"},
    {"name": "ImuBias", "sensor": "accel", "x": 0.4},
    {"name": "ImuBias", "sensor": "gyro", "x": -0.4, "axis": "random"},
    {"name": "ImuNoise", "sensor": "accel", "x": 0.8, "random_walk": 1e-3},
    {"name": "ImuNoise", "sensor": "gyro", "x": 1.0, "target": "belief"},
    {"name": "ImuGap", "duration": 0.1},
    {"name": "ExtrinsicRotationError", "angle": 0.8},
    {"name": "ExtrinsicTranslationError", "offset": "2 cm"},
    {"name": "FocalLengthError", "scale": 1.05},
    {"name": "PrincipalPointError", "offset": 20},
    {"name": "DistortionError", "scale": 1.32},
    {"name": "Occlusion", "rate": "30 %", "dynamics": 2},
    {"name": "Photometric", "brightness": -20, "gamma": 1.4},
    {"name": "ImageNoise", "sigma": 2.0},
    {"name": "MotionBlur", "length": 5, "angle": 45},
    {"name": "FrameDrop", "rate": 0.1},
]

#: each perturbation at its identity level
IDENTITY = [
    {"name": "TimeOffset", "offset": 0.0},
    {"name": "ImuBias", "magnitude": 0.0},
    {"name": "ImuNoise", "x": 0.0},
    {"name": "ImuGap", "duration": 0.0},
    {"name": "ExtrinsicRotationError", "angle": 0.0},
    {"name": "ExtrinsicTranslationError", "offset": 0.0},
    {"name": "FocalLengthError", "scale": 1.0},
    {"name": "PrincipalPointError", "offset": 0.0},
    {"name": "DistortionError", "scale": 1.0},
    {"name": "Occlusion", "rate": 0.0, "dynamics": 20},
    {"name": "Photometric"},
    {"name": "ImageNoise", "sigma": 0.0},
    {"name": "MotionBlur", "length": 0.0},
    {"name": "FrameDrop", "rate": 0.0},
]


def same_stream(a, b):
    return len(a) == len(b) and all(np.array_equal(x[k], y[k]) for x, y in zip(a, b) for k in y)


def test_every_perturbation_of_the_contract_is_registered():
    assert set(PERTURBATIONS) == {
        "ImuBias", "ImuNoise", "ExtrinsicRotationError", "ExtrinsicTranslationError",
        "FocalLengthError", "PrincipalPointError", "DistortionError", "Occlusion", "TimeOffset",
        "Photometric", "ImageNoise", "MotionBlur", "FrameDrop", "ImuGap",
    }
    assert {e["name"] for e in ALL} == set(PERTURBATIONS)


@settings(max_examples=20)
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(1, 19))
def test_full_stack_at_identity_levels_is_bit_identical(seed, steps):
    base, base_info = rollout(tiny_env(), seed=seed, steps=steps)
    obs, info = rollout(perturb(tiny_env(), IDENTITY), seed=seed, steps=steps)
    assert same_stream(obs, base)
    assert info["calibration"] == base_info["calibration"]


def test_spec_round_trips_through_perturbation_spec():
    env = perturb(tiny_env(), ALL)
    spec = perturbation_spec(env)
    assert [e["name"] for e in spec] == [e["name"] for e in ALL]
    assert spec[0]["offset"] == pytest.approx(0.005)  # canonical units: seconds
    assert spec[7]["offset"] == 2.0 and spec[11]["rate"] == pytest.approx(0.3)
    rebuilt = perturb(tiny_env(), spec)
    assert perturbation_spec(rebuilt) == spec
    a, ia = rollout(env, seed=5, steps=8)
    b, ib = rollout(rebuilt, seed=5, steps=8)
    assert same_stream(a, b) and ia["calibration"] == ib["calibration"]


def test_gymnasium_make_perturb_and_env_spec_rebuild_the_same_stack():
    env = perturb(gym.make(TINY_ID, frames=12), ALL)
    spec = env.spec
    assert [w.name for w in spec.additional_wrappers][-len(ALL):] == [e["name"] for e in ALL]
    rebuilt = gym.make(spec)  # from the spec alone
    assert perturbation_spec(rebuilt) == perturbation_spec(env)
    a, ia = rollout(env, seed=11, steps=10)
    b, ib = rollout(rebuilt, seed=11, steps=10)
    assert same_stream(a, b)
    assert ia["calibration"] == ib["calibration"]
    # and through JSON, as a run record would store it
    again = gym.make(gym.envs.registration.EnvSpec.from_json(spec.to_json()))
    assert perturbation_spec(again) == perturbation_spec(env)


def test_synthetic_tunnel_stack_rebuilds_from_env_spec():
    env = gym.make("vio_gym/SyntheticTunnel-v0", sequence_options={"duration": 0.5})
    env = perturb(env, [{"Occlusion": {"rate": 0.2}}, {"ImuBias": {"x": 0.0}}])
    rebuilt = gym.make(env.spec)
    a, _ = rollout(env, seed=0, steps=3)
    b, _ = rollout(rebuilt, seed=0, steps=3)
    assert same_stream(a, b)


def test_mapping_list_and_yaml_forms_agree(tmp_path):
    as_list = [{"name": "ImuBias", "x": 0.4}, {"name": "Occlusion", "rate": 0.3}]
    as_mapping = {"ImuBias": {"x": 0.4}, "Occlusion": {"rate": 0.3}}
    as_one_key = [{"ImuBias": {"x": 0.4}}, {"Occlusion": {"rate": 0.3}}]
    path = tmp_path / "stack.yaml"
    path.write_text("perturbations:\n  - ImuBias: {x: 0.4}\n  - {name: Occlusion, rate: 30 %}\n")
    specs = [perturbation_spec(perturb(tiny_env(), s)) for s in (as_list, as_mapping, as_one_key, str(path))]
    assert all(s == specs[0] for s in specs)
    assert perturbation_spec(perturb(tiny_env(), ["FocalLengthError"])) == [
        {"name": "FocalLengthError", "scale": 1.0, "cameras": "all"}
    ]


@pytest.mark.parametrize(
    ("entry", "value"),
    [
        ({"name": "ExtrinsicRotationError", "angle": 0.01, "unit": "rad"}, np.degrees(0.01)),
        ({"name": "ExtrinsicRotationError", "angle": "10 mrad"}, np.degrees(0.01)),
        ({"name": "ExtrinsicTranslationError", "offset": "5 mm"}, 0.5),
        ({"name": "ExtrinsicTranslationError", "offset": 0.03, "unit": "m"}, 3.0),
        ({"name": "Occlusion", "rate": 30, "unit": "%"}, 0.3),
        ({"name": "TimeOffset", "offset": "-2 ms"}, -0.002),
        ({"name": "ImuBias", "sensor": "gyro", "magnitude": "1 deg/s"}, np.radians(1.0)),
    ],
)
def test_units_convert_to_the_canonical_unit(entry, value):
    (parsed,) = parse_spec([entry])
    level = {k: v for k, v in parsed.kwargs.items() if isinstance(v, float)}
    assert list(level.values())[0] == pytest.approx(value)


@pytest.mark.parametrize(
    ("spec", "pattern"),
    [
        ([{"name": "ImuBais", "x": 1}], r"\[0\] name: unknown perturbation 'ImuBais' \(did you mean 'ImuBias'\?\)"),
        ([{"name": "ImuBias"}, {"name": "occlusion"}], r"\[1\] name: .*did you mean 'Occlusion'"),
        ([{"name": "Occlusion", "rat": 0.3}], r"\[0\] Occlusion.rat: unknown argument 'rat' \(did you mean 'rate'\?\)"),
        ([{"name": "ExtrinsicTranslationError", "offset": "2 deg"}], r"\[0\] ExtrinsicTranslationError.offset: wrong unit 'deg'"),
        ([{"name": "ExtrinsicRotationError", "angle": 1, "unit": "cm"}], r"\[0\] ExtrinsicRotationError.angle: wrong unit 'cm'"),
        ([{"name": "ImuBias", "sensor": "accel", "magnitude": "1 rad/s"}], r"ImuBias.magnitude: wrong unit"),
        ([{"name": "FocalLengthError", "scale": "2 px"}], r"FocalLengthError.scale: is dimensionless"),
        ([{"name": "ImuBias"}, {"name": "Occlusion", "rate": 1.5}], r"\[1\] Occlusion.rate: must be <= 1"),
        ([{"name": "FocalLengthError", "scale": -1.0}], r"\[0\] FocalLengthError.scale: must be > 0"),
        ([{"name": "DistortionError", "scale": -0.5}], r"\[0\] DistortionError.scale: must be >= 0"),
        ([{"name": "FocalLengthError", "target": "measurement"}], r"FocalLengthError.target: FocalLengthError changes the belief"),
        ([42], r"\[0\]: an entry is"),
        ([{"name": "ExtrinsicRotationError", "angle": 1, "axis": ["a", "b", "c"]}],
         r"\[0\] ExtrinsicRotationError.axis: axis must be a non-zero 3-vector"),
        ([{"name": "PrincipalPointError", "offset": 5, "direction": [[1, 2], [3]]}],
         r"\[0\] PrincipalPointError.direction: axis must be a non-zero 2-vector"),
    ],
)
def test_bad_specs_are_one_error_naming_the_entry(spec, pattern):
    with pytest.raises(PerturbationError, match=pattern):
        perturb(tiny_env(), spec)


def test_yaml_errors_name_the_file_and_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("- ImuBias: {x: 0.4}\n- Occlusion: {rate: 2.0}\n")
    with pytest.raises(PerturbationError) as err:
        perturb(tiny_env(), str(path))
    assert str(err.value).startswith(f"{path}:2: [1] Occlusion.rate")
    path.write_text("- ImuBias: {x: [0.4\n")
    with pytest.raises(PerturbationError, match="malformed YAML"):
        perturb(tiny_env(), str(path))
    with pytest.raises(PerturbationError, match="cannot read"):
        perturb(tiny_env(), str(tmp_path / "missing.yaml"))


def test_paper_level_tables_are_exactly_the_papers():
    tables, seeds = load_levels(PAPER)
    assert seeds == (0, 1, 2)
    x = (-2.0, -1.6, -1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2, 1.6, 2.0)
    for key in ("b_a", "b_g", "sigma_a", "sigma_g"):
        assert tables[key].axes == {"x": x}
    assert tables["b_a"].fixed["nominal"] == 0.1
    assert "nominal" not in tables["sigma_a"].fixed  # the sequence's calibration: x = 0 is the identity
    assert sorted(tables["R_IC"].axes["angle"]) == sorted([0.0] + [s * v for v in (0.4, 0.8, 1.2, 1.6, 2.0) for s in (1, -1)])
    assert sorted(tables["t_IC"].axes["offset"]) == list(range(-5, 6))
    assert tables["f"].axes["scale"] == (0.89, 0.91, 0.93, 0.95, 0.98, 1.0, 1.02, 1.05, 1.07, 1.1, 1.12)
    assert sorted(tables["c_p"].axes["offset"]) == list(range(-50, 51, 10))
    assert tables["k1"].axes["scale"] == (0.5, 0.58, 0.66, 0.76, 0.87, 1.0, 1.15, 1.32, 1.51, 1.74, 2.0)
    occ = tables["occlusion"]
    assert occ.axes["rate"] == pytest.approx((0.0335, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9))
    assert occ.axes["dynamics"] == (0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20)
    assert len(occ.entries()) == 90
    for key, table in tables.items():
        if key != "occlusion":
            assert len(table.entries()) == 11, key


def test_every_paper_level_builds_a_wrapper():
    tables, _ = load_levels(PAPER)
    for table in tables.values():
        for entry in table.entries():
            env = perturb(tiny_env(frames=2), [entry])
            env.reset(seed=0)


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_the_perturbed_env_passes_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    env = perturb(tiny_env(frames=8), ALL)
    check_env(env, skip_render_check=True)


@pytest.mark.parametrize("module", ["imu", "calibration", "occlusion", "image", "spec"])
def test_docstring_examples_run(module):
    import doctest
    import importlib

    mod = importlib.import_module(f"vio_gym.wrappers.{module}")
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
