"""The compiled estimator's named inputs: the options vector from one field list
(:data:`OPTIONS`) and the refinement's named start and points (no positional lists)."""
import numpy as np
from numba import njit

from vservo_gym.vision.estimation import DEFAULT_OPTIONS, EstimatorOptions
from vservo_gym.vision.estimation.compiled import OPTIONS, RefineStart, RowPoints, pack_options
from vservo_gym.vision.estimation.core import _select_z, spread_threshold

O = OPTIONS.at


def test_options_round_trip_by_name():
    o = EstimatorOptions(noise_sigma=0.004, model_selection=False, n_refs=5, max_iter=17)
    back = OPTIONS.unpack(pack_options(o))
    for name in ("z_min", "tol_rank", "tol_vert", "noise_tol", "max_iter", "n_refs", "doubt_dtheta", "doubt_ratio",
                 "max_view", "outlier_residual"):
        assert back[name] == float(getattr(o, name)), name
    assert back["model_selection"] == 0.0 and back["noise_sigma"] == 0.004
    assert back["select_z"] == _select_z(o) and back["min_spread"] == spread_threshold(o)
    assert OPTIONS.unpack(pack_options(DEFAULT_OPTIONS))["noise_sigma"] == (
        -1.0 if DEFAULT_OPTIONS.noise_sigma is None else DEFAULT_OPTIONS.noise_sigma)


def test_options_vector_is_the_positional_one_of_0_6_bit_for_bit():
    for o in (DEFAULT_OPTIONS, EstimatorOptions(noise_sigma=0.01, model_selection=False)):
        old = np.array([o.z_min, o.tol_rank, o.tol_vert, o.noise_tol, o.max_iter, o.n_refs, o.doubt_dtheta,
                        o.doubt_ratio, o.model_selection, -1.0 if o.noise_sigma is None else o.noise_sigma,
                        _select_z(o), spread_threshold(o), o.max_view, o.outlier_residual])
        np.testing.assert_array_equal(pack_options(o).view(np.int64), old.view(np.int64))


@njit(cache=True)
def _read(start, pts, opt):
    return (start.theta_cf, start.two, start.status, start.n_use, start.r0, pts.q[1], pts.vis[2],
            opt[O.max_iter], opt[O.outlier_residual])


def test_named_forms_round_trip_through_numba():
    start = RefineStart(0.25, 0.5, True, 3, -0.1, 0.2, False, 0.3, np.nan, False, 2, 1)
    y = np.arange(3.0)
    pts = RowPoints(y, y + 1, y + 2, y + 3, y + 4, np.ones(3, np.bool_), np.array([True, False, True]))
    opt = pack_options(EstimatorOptions(max_iter=23))
    assert _read(start, pts, opt) == (0.25, True, 3, 2, 1, 5.0, True, 23.0, opt[-1])
