"""The test matrix of every config's field specs (vservo_gym.core.fields), from the specs alone:
for each spec'd field, the closed ends are accepted and stored in their canonical type, the
values just outside (and an open end itself) are refused with ValueError, a wrong type, a bool
and NaN with the one-line message of the spec's own check, naming the field."""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from vservo_gym.core import fields as F
from vservo_gym.envs.observation import ObservationConfig
from vservo_gym.policies.analytic_options import AnalyticOptions
from vservo_gym.policies.planner import PlannerOptions
from vservo_gym.rl.obs import ObsSpec
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.sim.scenes import RandomSceneSpec
from vservo_gym.vision.camera import CameraIntrinsics
from vservo_gym.vision.estimation.core import EstimatorOptions
from vservo_gym.vision.pixels import FrontendOptions, ImageOptions

#: every config dataclass whose fields are spec'd, with the keywords a valid instance needs
CONFIGS: dict[type, dict[str, Any]] = {
    ParkingConfig: {}, RobotLimits: {}, RandomSceneSpec: {},
    CameraIntrinsics: {"fu": 700.0, "fv": 700.0, "u0": 0.0, "v0": 0.0, "width": 680, "height": 420},
    AnalyticOptions: {}, PlannerOptions: {}, EstimatorOptions: {}, FrontendOptions: {}, ImageOptions: {},
    ObservationConfig: {}, ObsSpec: {"n_features": 4},
}
#: where a cross-field rule (explicit code after the spec checks) would refuse a spec'd end,
#: the other fields set so that only the spec decides
CROSS: dict[tuple[type, str], dict[str, Any]] = {
    (ParkingConfig, "min_depth"): {"scene": "random", "random_spec": RandomSceneSpec(x_range=(20.0, 30.0))},
    (RandomSceneSpec, "z_range"): {"min_abs_height": 0.0},
    (PlannerOptions, "horizon_s"): {"step_s": 10.0, "segments_s": (1.0,)},
    (PlannerOptions, "step_s"): {"horizon_s": 600.0},
    (PlannerOptions, "segments_s"): {"horizon_s": 600.0},
    (PlannerOptions, "goal_radius"): {"band_max": 1.0},
}
#: specs whose lowest entry a cross-field rule forbids: x_range is in front of the goal (low > 0)
POSITIVE_LOW = {(RandomSceneSpec, "x_range")}


def _out(x: float, direction: float) -> float:
    """The next float beyond ``x`` towards ``direction``."""
    return float(np.nextafter(x, direction))


def _cases(spec: F.Spec) -> tuple[list[Any], list[Any], list[Any]]:
    """(accepted, ValueError, TypeError) values of a spec."""
    ok, bad, wrong = [], [], [object()] + ([] if spec.kind == "choice" else ["x"])
    lo, hi = spec.low, spec.high
    if spec.kind == "real":
        for end, away, is_open in ((lo, -math.inf, spec.low_open), (hi, math.inf, spec.high_open)):
            if math.isfinite(end):
                (bad if is_open else ok).append(end)
                if not is_open:
                    bad.append(_out(end, away))
        bad += [math.nan, -math.inf] + ([] if spec.inf_ok else [math.inf])
        ok += ([math.inf] if spec.inf_ok else []) + ([None] if spec.none_ok else [])
        wrong += [True, np.array(1.0)] + ([] if spec.none_ok else [None])
    elif spec.kind == "int":
        ok += [int(lo), int(hi), np.int64(hi)]
        bad += [int(lo) - 1, int(hi) + 1]
        wrong += [float(lo), True, math.nan, None]
    elif spec.kind == "bool":
        ok += [True, False, np.bool_(False)]
        wrong += [1, "no", math.nan, None]
    elif spec.kind == "choice":
        ok += list(spec.options)
        bad += ["no such " + spec.options[0]]
        wrong += [1, math.nan, None]
    elif spec.kind == "instance":
        ok += [None] if spec.none_ok else []
        wrong += [] if spec.none_ok else [None]
    elif spec.kind == "pair":
        ok += [(lo, hi), [lo, lo], np.array([hi, hi])]
        bad += [(_out(lo, -math.inf), hi), (lo, _out(hi, math.inf)), (math.nan, hi), (lo, hi, hi)]
        bad += [(hi, lo)] if spec.ordered else []
        wrong += [None, (True, False), ("a", "b")]
    elif spec.kind == "reals":
        n0, n1 = spec.sizes
        end = lo if not spec.low_open else hi
        ok += [(end,) * n0, [hi] * n1, np.array([hi] * n1)] + ([None] if spec.none_ok else [])
        bad += [(hi,) * (n1 + 1), (math.nan,) * n0, (_out(hi, math.inf),) * n0]
        bad += [(lo,) * n0 if spec.low_open else (_out(lo, -math.inf),) * n0]
        bad += [()] if n0 > 0 else []
        wrong += [True] + ([] if spec.none_ok else [None])
    return ok, bad, wrong


def _fields():
    for cls in CONFIGS:
        for name, spec in F.specs(cls).items():
            if spec.kind != "custom":
                yield pytest.param(cls, name, spec, id=f"{cls.__name__}.{name}")


def _make(cls: type, name: str, value: Any) -> Any:
    return cls(**{**CONFIGS[cls], **CROSS.get((cls, name), {}), name: value})


def _canonical(spec: F.Spec, value: Any) -> Any:
    if value is None or spec.kind in ("instance", "choice"):
        return value
    if spec.kind == "real":
        return float(value)
    if spec.kind == "int":
        return int(value)
    if spec.kind == "bool":
        return bool(value)
    return tuple(float(x) for x in value)


@pytest.mark.parametrize("cls, name, spec", list(_fields()))
def test_spec_matrix(cls, name, spec):
    label = F.label(cls, name)
    ok, bad, wrong = _cases(spec)
    if (cls, name) in POSITIVE_LOW:  # its spec's low end is refused by the explicit rule after it
        ok = [v for v in ok if np.asarray(v).min() > 0]
    for value in ok:
        stored = getattr(_make(cls, name, value), name)
        want = _canonical(spec, value)
        assert stored == want and type(stored) is type(want), (label, value, stored)
    for value, err in [(v, ValueError) for v in bad] + [(v, TypeError) for v in wrong]:
        with pytest.raises(err) as info:
            _make(cls, name, value)
        msg = str(info.value)
        assert msg.startswith(f"{label} must be ") and "\n" not in msg, (label, value, msg)
        with pytest.raises(err) as direct:  # the constructor's message is the spec's own check's
            F.check(spec, value, label)
        assert str(direct.value) == msg


@pytest.mark.parametrize("cls", list(CONFIGS), ids=lambda c: c.__name__)
def test_docstring_table_comes_from_the_specs(cls):
    doc = " ".join(cls.__doc__.split())
    assert "{spec_table}" not in doc
    for name, spec in F.specs(cls).items():
        assert f"``{name}``" in doc and " ".join(F.describe(spec).split()) in doc, name


def test_every_config_dataclass_with_checks_is_in_the_matrix():
    import vservo_gym.sim.simulator  # noqa: F401
    found = {c for c in CONFIGS if F.specs(c)}
    assert found == set(CONFIGS)
    assert all(dataclasses.is_dataclass(c) for c in CONFIGS)


def test_readme_keyword_table_is_the_one_the_specs_generate():
    from vservo_gym.tools import spec_tables

    text = spec_tables.README.read_text()
    assert spec_tables.updated(text) == text, "run python -m vservo_gym.tools.spec_tables --write"
    for name, spec in {**F.specs(ParkingConfig), **F.specs(RobotLimits)}.items():
        if name != "limits":
            assert f"| `{name}` |" in text and F.describe(spec).replace("``", "`") in text, name


def test_command_line_ranges_are_the_config_specs():
    import argparse

    from vservo_gym.tools.argtypes import spec_float

    parse = spec_float(ImageOptions, "blur_sigma")
    assert parse("20") == 20.0 and parse("0") == 0.0
    for bad in ("20.000001", "-1e-9", "nan", "inf", "x"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(bad)
    with pytest.raises(argparse.ArgumentTypeError, match=r"^expected a number in \[0.0, 1.0\], got '1.5'$"):
        spec_float(ParkingConfig, "dropout")("1.5")
    with pytest.raises(ValueError, match="closed real range"):
        spec_float(ParkingConfig, "dt")  # (0, 1]: float_in has no open end
