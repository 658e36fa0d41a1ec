"""Strict inputs of the policies (issue 10): every field of AnalyticOptions and PlannerOptions,
and the policies' constructor arguments, checked for type, finiteness and a documented range,
with TypeError / ValueError messages that start with the field's name."""
from __future__ import annotations

import dataclasses
import math
import numbers

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from vservo_gym.policies import AnalyticOptions, AnalyticPolicy, OraclePolicy, PlannerOptions, PlannerOracle, PolarPBVSPolicy, \
    VisibilityPlanner
from vservo_gym.sim.scenes import PAPER_CAMERA

PI = math.pi
NAN, INF = math.nan, math.inf

# The documented ranges, written out independently of the implementation:
# ("real", low, high, low open, None ok), ("int", low, high), ("bool",), ("seq", low, high, low open, None ok, min len, max len)
_B = ("bool",)
ANALYTIC = {
    "error_from_motion": _B, "structure_refine": _B, "latch_stop": _B, "hold_excitation": _B, "dock_lever": _B,
    "theta_gain": ("real", 0, 1, True, False), "t_gain": ("real", 0, 1, True, False), "rho_gain": ("real", 0, 1, True, False),
    "pos_hold": ("real", 0, 1, True, True), "hold_window": ("int", 1, 10_000), "stop_heading": ("real", 0, PI, True, True),
    "stop_window": ("int", 1, 10_000), "release_factor": ("real", 1, 1e3, True, False), "release_window": ("int", 1, 10_000),
    "accel_limits": ("seq", 0, 1e3, True, True, 2, 2), "freeze_band": ("real", 0, 1e3, True, True),
    "dock_lateral": ("real", 0, 1, True, True), "dock_heading": ("real", 0, PI, True, False), "dock_window": ("int", 1, 10_000),
    "dock_restart": ("real", 1, 1e3, True, True), "clock_cap": ("real", 0, 1e6, True, True),
    "scale_min": ("real", 0, 1e3, False, False), "depth_weight_min": ("real", 0, 1e3, False, False),
}
PLANNER = {
    "horizon_s": ("real", 0, 600, True, False), "segments_s": ("seq", 0, 600, True, False, 1, 8), "step_s": ("real", 0, 10, True, False),
    "v_levels": ("seq", -1, 1, False, False, 1, 21), "w_levels": ("seq", -1, 1, False, False, 1, 21),
    **{n: ("real", 0, 100, True, False) for n in ("gamma", "near_gamma", "k", "h_gain")},
    **{n: ("real", 0, 1e6, False, False) for n in ("heading_weight", "final_weight", "visibility_weight", "lost_weight",
                                                    "collision_weight", "switch_cost")},
    "need_visible": ("int", 0, 64), "lost_grace_s": ("real", 0, 600, False, False), "fov_shrink": ("real", 0, 1, True, False),
    "collision_distance": ("real", 0, 10, False, False), "goal_radius": ("real", 0, 1, True, False),
    "near_radius": ("real", 0, 10, False, False), "near_heading": ("real", 0, PI, False, False),
    "band_gain": ("real", 0, 100, False, False), "band_rate": ("real", 0, 1, True, False),
    "band_max": ("real", 0, 1, True, False), "goal_heading": ("real", 0, PI, True, False), "depth_prior": ("real", 0, 1e3, True, False),
    "prior_weight": ("real", 0, 1e3, True, False),
}
SPECS = {AnalyticOptions: ANALYTIC, PlannerOptions: PLANNER}


def _real_error(v, lo, hi, lo_open):
    """The exception class the check of a real must raise for ``v`` (None: valid)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        return TypeError
    try:
        x = float(v)
    except OverflowError:
        return ValueError
    return None if math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi else ValueError


def expected_error(spec, v):
    """TypeError / ValueError that a field of ``spec`` must raise for ``v``, or None if ``v`` is valid."""
    kind = spec[0]
    if kind == "bool":
        return None if isinstance(v, (bool, np.bool_)) else TypeError
    if kind == "int":
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            return TypeError
        return None if spec[1] <= v <= spec[2] else ValueError
    if v is None:
        return None if spec[4] else TypeError
    if kind == "real":
        return _real_error(v, *spec[1:4])
    if isinstance(v, np.ndarray) and v.ndim == 1 and v.dtype.kind in "iuf":
        v = v.tolist()
    if not isinstance(v, (list, tuple)):
        return TypeError
    if not spec[5] <= len(v) <= spec[6]:
        return ValueError
    return next((e for e in (_real_error(x, *spec[1:4]) for x in v) if e is not None), None)


def canonical(spec, v) -> bool:
    """Is the stored ``v`` of the canonical type (float, int, bool, tuple of floats, None) and valid?"""
    if v is None:
        return spec[0] in ("real", "seq") and spec[4]
    types = {"bool": bool, "int": int, "real": float, "seq": tuple}
    ok = type(v) is types[spec[0]] and (spec[0] != "seq" or all(type(x) is float for x in v))
    return ok and expected_error(spec, v) is None


def cross_errors(cls, o) -> list[str]:
    """The fields of the constraints between fields (PlannerOptions) that ``o`` (a namespace of the values) violates."""
    if cls is not PlannerOptions:
        return []
    bad = []
    if not o.horizon_s / 10_000 <= o.step_s <= o.horizon_s:
        bad += ["step_s", "horizon_s"]
    if max(o.segments_s) > o.horizon_s:
        bad += ["segments_s", "horizon_s"]
    if o.band_max < o.goal_radius:
        bad += ["band_max", "goal_radius"]
    return bad


def test_specs_cover_every_field_and_the_defaults_are_valid():
    for cls, spec in SPECS.items():
        assert set(spec) == {f.name for f in dataclasses.fields(cls)}, cls
        for o in (cls(), AnalyticOptions.paper()) if cls is AnalyticOptions else (cls(),):
            assert all(canonical(spec[n], getattr(o, n)) for n in spec), o
            assert dataclasses.replace(o) == o and hash(dataclasses.replace(o)) == hash(o)


# ----------------------------------------------------------------------------- regressions (the fuzzing pass)
REGRESSIONS = [  # each was accepted silently, or refused with a message that did not name the field
    (AnalyticOptions, "error_from_motion", "10", TypeError), (PlannerOptions, "k", True, TypeError),
    (PlannerOptions, "h_gain", None, TypeError), (PlannerOptions, "v_levels", (NAN, 1.0), ValueError),
    (AnalyticOptions, "t_gain", np.array([1.0]), TypeError), (AnalyticOptions, "hold_window", 1e300, TypeError),
    (AnalyticOptions, "theta_gain", "0.1", TypeError), (AnalyticOptions, "hold_window", [3], TypeError),
    (AnalyticOptions, "hold_window", "3", TypeError), (AnalyticOptions, "release_factor", "3", TypeError),
    (AnalyticOptions, "pos_hold", NAN, ValueError), (AnalyticOptions, "accel_limits", (0.5,), ValueError),
    (AnalyticOptions, "dock_restart", -INF, ValueError), (AnalyticOptions, "latch_stop", 0, TypeError),
    (PlannerOptions, "horizon_s", 1e300, ValueError), (PlannerOptions, "horizon_s", "12", TypeError),
    (PlannerOptions, "need_visible", 2.5, TypeError), (PlannerOptions, "segments_s", ("1",), TypeError),
    (PlannerOptions, "step_s", 1e-9, ValueError), (PlannerOptions, "band_max", 0.001, ValueError),
    (PlannerOptions, "visibility_weight", -1.0, ValueError), (PlannerOptions, "w_levels", [], ValueError),
    (PlannerOptions, "goal_heading", INF, ValueError), (PlannerOptions, "gamma", 10 ** 400, ValueError),
]


@pytest.mark.parametrize("cls,name,value,exc", REGRESSIONS, ids=[f"{c[0].__name__}.{c[1]}={c[2]!r}"[:48] for c in REGRESSIONS])
def test_fuzzed_options_are_refused_naming_the_field(cls, name, value, exc):
    with pytest.raises(exc, match=rf"^{name} must be "):
        cls(**{name: value})


_POLICIES = [  # constructor arguments of the policies
    (lambda: AnalyticPolicy(dt="0.1"), TypeError, "dt"), (lambda: AnalyticPolicy(dt=0.0), ValueError, "dt"),
    (lambda: AnalyticPolicy(eps=NAN), ValueError, "eps"), (lambda: AnalyticPolicy(v_max="1"), TypeError, "v_max"),
    (lambda: AnalyticPolicy(w_max=-1.0), ValueError, "w_max"), (lambda: AnalyticPolicy(options="fast"), TypeError, "options"),
    (lambda: AnalyticPolicy(paper_plain="no"), TypeError, "paper_plain"), (lambda: AnalyticPolicy(hold_windw=3), TypeError, "hold_windw"),
    (lambda: AnalyticPolicy(gains=(1, 2)), TypeError, "gains"), (lambda: AnalyticPolicy(estimator="fast"), TypeError, "estimator"),
    (lambda: AnalyticPolicy(action_space=gym.spaces.Box(-1, 1, (3,))), ValueError, "action_space"),
    (lambda: AnalyticPolicy(action_space=gym.spaces.Box(0.5, 1, (2,))), ValueError, "action_space"),
    (lambda: AnalyticPolicy(action_space="box"), TypeError, "action_space"),
    (lambda: AnalyticPolicy(theta_gain=2.0), ValueError, "theta_gain"),
    (lambda: PolarPBVSPolicy(gamma=None), TypeError, "gamma"), (lambda: PolarPBVSPolicy(eps_h=-1.0), ValueError, "eps_h"),
    (lambda: PolarPBVSPolicy(depth_scale=INF), ValueError, "depth_scale"), (lambda: PolarPBVSPolicy(eps_pos="0"), TypeError, "eps_pos"),
    (lambda: OraclePolicy(np.full((3, 3), NAN), lambda: np.zeros(3)), ValueError, "points_star"),
    (lambda: OraclePolicy(np.zeros((3, 3)), None), TypeError, "pose_fn"),
    (lambda: OraclePolicy(np.zeros((3, 3)), lambda: np.zeros(3), eps=-0.1), ValueError, "eps"),
    (lambda: VisibilityPlanner(camera="cam"), TypeError, "camera"), (lambda: VisibilityPlanner(), ValueError, "camera"),
    (lambda: VisibilityPlanner(camera=PAPER_CAMERA, min_depth=-1.0), ValueError, "min_depth"),
    (lambda: VisibilityPlanner(camera=PAPER_CAMERA, limits="x"), TypeError, "limits"),
    (lambda: VisibilityPlanner(camera=PAPER_CAMERA, options={"k": 1.0}), TypeError, "options"),
    (lambda: VisibilityPlanner(camera=PAPER_CAMERA, dt=NAN), ValueError, "dt"),
    (lambda: PlannerOracle(1, lambda: np.zeros(3), camera=PAPER_CAMERA), TypeError, "points_fn"),
    (lambda: PlannerOracle(lambda: np.zeros((3, 3)), lambda: np.zeros(3), camera=[]), TypeError, "camera"),
]


@pytest.mark.parametrize("make,exc,name", _POLICIES, ids=[f"{i}-{c[2]}" for i, c in enumerate(_POLICIES)])
def test_policy_arguments_are_checked(make, exc, name):
    with pytest.raises(exc, match=rf"^{name} (must|is not) "):
        make()


def test_valid_policy_arguments_still_work():
    box = gym.spaces.Box(np.array([0.0, -1.0], np.float32), np.array([1.0, 1.0], np.float32))  # forward only
    pol = AnalyticPolicy(dt=np.float32(0.05), eps=0, v_max=INF, w_max=np.int64(2), action_space=box, pos_hold=None)
    assert type(pol.dt) is float and pol.eps == 0.0 and pol.pos_hold is None and pol.high.tolist() == [1.0, 1.0]
    assert PolarPBVSPolicy(gamma=np.float64(0.5), eps_h=0).gamma == 0.5
    assert OraclePolicy([[2.0, 0.1, -0.3], [2.5, 0.0, -0.2]], lambda: np.zeros(3)).points_star.shape == (2, 3)
    planner = VisibilityPlanner(camera=[PAPER_CAMERA, PAPER_CAMERA], min_depth=1, options=PlannerOptions(segments_s=[1, 2]))
    assert planner.min_depth == 1.0 and planner.planner_options.segments_s == (1.0, 2.0)


# ----------------------------------------------------------------------------- every field: one bad type, one bad range
BAD = {  # field: (a value of a wrong type, a value of the right type out of range (None: a bool has no range))
    "error_from_motion": ("yes", None), "structure_refine": (1, None), "latch_stop": (None, None), "hold_excitation": ("", None),
    "dock_lever": (np.float64(1.0), None), "theta_gain": ("0.05", 0.0), "t_gain": ([0.03], 1.5), "rho_gain": (None, -0.5),
    "pos_hold": ("2mm", 0.0), "hold_window": (3.0, 0), "stop_heading": ((0.003,), 4.0), "stop_window": (True, 10_001),
    "release_factor": (np.array(3.0), 1.0), "release_window": ("10", -1), "accel_limits": ("fast", (0.5, 0.0)),
    "freeze_band": (b"3", INF), "dock_lateral": ([], 2.0), "dock_heading": (None, 0.0), "dock_window": (np.float32(3), 0),
    "dock_restart": ("10", 1.0), "clock_cap": (False, 0.0), "scale_min": (None, -1e-3), "depth_weight_min": ({}, NAN),
    "horizon_s": ("12", 0.0), "segments_s": (1.0, (0.0, 1.0)), "step_s": (None, 11.0), "v_levels": ("abc", (0.0, 2.0)),
    "w_levels": ((True, 1.0), tuple(np.linspace(-1, 1, 22))), "gamma": (True, 0.0), "near_gamma": ("2", 0.0), "k": (None, 101.0),
    "h_gain": ("1.5", -1.5),
    "heading_weight": ([0.5], -0.5), "final_weight": (None, NAN), "need_visible": (3.0, 65), "visibility_weight": ("2", -2.0),
    "lost_weight": (np.array([50.0]), 1e7), "lost_grace_s": (None, -0.5), "fov_shrink": ("0.9", 0.0),
    "collision_distance": (None, 11.0), "collision_weight": (True, -1.0), "switch_cost": ("0.3", INF), "goal_radius": (None, 0.0),
    "near_radius": ("0.1", -0.1), "near_heading": ("0.2", -0.1), "band_gain": (None, 101.0), "band_rate": ([0.05], 0.0), "band_max": ("0.03", 1.5),
    "goal_heading": (None, 0.0), "depth_prior": ("2.5", 0.0), "prior_weight": (None, 0.0),
}
_CASES = [(cls, n, v, exc) for cls, spec in SPECS.items() for n in spec
          for v, exc in ((BAD[n][0], TypeError), (BAD[n][1], ValueError)) if not (exc is ValueError and v is None)]


def test_bad_table_covers_every_field():
    assert set(BAD) == set(ANALYTIC) | set(PLANNER)


@pytest.mark.parametrize("cls,name,value,exc", _CASES, ids=[f"{c[1]}-{c[3].__name__}" for c in _CASES])
def test_every_field_refuses_a_bad_type_and_a_bad_range(cls, name, value, exc):
    assert expected_error(SPECS[cls][name], value) is exc  # the table agrees with the documented spec
    with pytest.raises(exc, match=rf"^{name} must be "):
        cls(**{name: value})


def test_range_edges_are_accepted():
    a = AnalyticOptions(theta_gain=1, hold_window=10_000, stop_window=1, release_factor=1e3, accel_limits=[1e3, 1e-9],
                        stop_heading=PI, dock_restart=None, clock_cap=1e6, scale_min=0, depth_weight_min=1e3, freeze_band=None)
    assert a.accel_limits == (1e3, 1e-9) and a.theta_gain == 1.0 and type(a.scale_min) is float
    p = PlannerOptions(horizon_s=600, step_s=0.06, segments_s=(600,), v_levels=(-1, 1), w_levels=np.linspace(-1, 1, 21),
                       need_visible=0, lost_grace_s=0, switch_cost=0, visibility_weight=0, lost_weight=0, band_max=0.003)
    assert p.segments_s == (600.0,) and len(p.w_levels) == 21 and p.need_visible == 0
    assert np.isfinite(p.pack()).all() and p.grid().shape == (2 * 21, 3)


# ----------------------------------------------------------------------------- numpy scalars
def test_numpy_scalars_and_arrays_are_normalised():
    a = AnalyticOptions(theta_gain=np.float32(0.5), hold_window=np.int64(4), latch_stop=np.bool_(False), pos_hold=np.float64(0.001),
                        accel_limits=np.array([0.5, 2.0], np.float32), dock_window=np.uint8(2))
    plain = AnalyticOptions(theta_gain=0.5, hold_window=4, latch_stop=False, pos_hold=0.001, accel_limits=(0.5, 2.0), dock_window=2)
    assert type(a.theta_gain) is float and type(a.hold_window) is int and type(a.latch_stop) is bool and type(a.dock_window) is int
    assert type(a.accel_limits) is tuple and all(type(x) is float for x in a.accel_limits)
    assert a == plain and hash(a) == hash(plain)
    p = PlannerOptions(v_levels=np.array([-1, 0, 1]), segments_s=[np.float32(2.0)], need_visible=np.int32(2), k=np.float64(2.0))
    assert p.v_levels == (-1.0, 0.0, 1.0) and all(type(x) is float for x in p.v_levels) and p.segments_s == (2.0,)
    assert type(p.need_visible) is int and type(p.k) is float
    assert hash(p) == hash(PlannerOptions(v_levels=(-1.0, 0.0, 1.0), segments_s=(2.0,), need_visible=2, k=2.0))


# ----------------------------------------------------------------------------- property
_ELEMENT = st.one_of(st.floats(-1, 1), st.floats(0, 20), st.integers(-2, 3), st.floats(), st.booleans(), st.text(max_size=1), st.none())
_ANY = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 20_000), st.integers(), st.floats(), st.floats(0, 1), st.floats(0, 20),
    st.sampled_from([NAN, INF, -INF, 1e300, -1e300, 1e-300, 10 ** 400, -(10 ** 400)]), st.text(max_size=3),
    st.sampled_from([np.float32(0.5), np.float64(2.0), np.int64(3), np.uint8(200), np.bool_(True), np.float32(NAN)]),
    st.builds(np.array, st.floats(0, 1)),  # a 0-d array is not a number
    st.lists(_ELEMENT, max_size=25), st.lists(st.floats(-1, 1) | st.floats(0.01, 5), min_size=1, max_size=8).map(tuple),
    st.lists(st.floats(), max_size=6).map(np.array), st.lists(st.integers(-1, 1), min_size=1, max_size=5).map(np.array),
    st.sampled_from([np.zeros((2, 2)), np.array(["a", "b"]), np.array([True, False]), (1.0, "2"), {"a": 1}]),
)


def _good(spec):
    """Values within ``spec`` (so that the successful constructions get exercised too)."""
    kind = spec[0]
    if kind == "bool":
        return st.booleans()
    if kind == "int":
        return st.integers(spec[1], spec[2])
    num = st.floats(spec[1], spec[2], exclude_min=spec[3])
    base = num if kind == "real" else st.lists(num, min_size=spec[5], max_size=spec[6]).map(tuple)
    return st.one_of(st.none(), base) if spec[4] else base


@pytest.mark.parametrize("cls", [AnalyticOptions, PlannerOptions])
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_property_options_canonical_or_named_error(cls, data):
    spec = SPECS[cls]
    names = st.sampled_from(sorted(spec))
    keys = data.draw(st.lists(names, min_size=1, max_size=4, unique=True))
    kw = {k: data.draw(_good(spec[k]) if data.draw(st.booleans(), label=f"{k} in range") else _ANY, label=k) for k in keys}
    bad = {k: expected_error(spec[k], v) for k, v in kw.items() if expected_error(spec[k], v) is not None}
    try:
        o = cls(**kw)
    except (TypeError, ValueError) as err:
        msg = str(err)
        event("refused: a bad field" if bad else "refused: fields valid alone, not together")
        if bad:
            named = [k for k in bad if msg.startswith(f"{k} must be ")]
            assert named, (kw, err)
            assert type(err) is bad[named[0]], (kw, err)
        else:  # every field valid on its own: a constraint between fields, a ValueError naming one of them
            merged = {f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)}
            merged.update({k: (tuple(float(x) for x in v) if spec[k][0] == "seq" and v is not None else v) for k, v in kw.items()})
            involved = cross_errors(cls, type("O", (), merged))
            assert type(err) is ValueError and any(msg.startswith(f"{k} must be ") for k in involved), (kw, err)
        return
    event("accepted")
    assert not bad, (kw, bad)
    assert not cross_errors(cls, o), kw
    for f in dataclasses.fields(cls):
        assert canonical(spec[f.name], getattr(o, f.name)), (f.name, getattr(o, f.name))
    for k, v in kw.items():
        back = getattr(o, k)
        if spec[k][0] == "seq" and v is not None:
            assert back == tuple(float(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v))
        else:
            assert back == v or (back is None and v is None)
