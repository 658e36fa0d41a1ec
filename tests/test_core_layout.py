"""vservo_gym.core.layout: the one field list behind the kernels' parameter vectors."""
import numpy as np
import pytest
from numba import njit

from vservo_gym.core.layout import Layout

P = Layout("dt", ("start", 3), "v_max")
I = P.at  # numba freezes a global namedtuple, not the Layout object's attribute


def test_indices_follow_the_declared_order_and_widths():
    assert (P.at.dt, P.at.start, P.at.v_max, P.size) == (0, 1, 4, 5)


def test_pack_unpack_round_trip():
    values = {"dt": 0.1, "start": np.array([1.0, -2.0, 3.5]), "v_max": 0.7}
    back = P.unpack(P.pack(**values))
    assert back["dt"] == 0.1 and back["v_max"] == 0.7 and back["start"].tolist() == [1.0, -2.0, 3.5]


def test_pack_fills_rows_of_a_matrix():
    m = np.zeros((2, P.size))
    P.pack(m, dt=0.2, start=(1, 2, 3), v_max=1)
    assert m.tolist() == [[0.2, 1, 2, 3, 1]] * 2


def test_numba_reads_the_indices_as_constants():
    @njit
    def f(p):
        return p[I.v_max] - p[I.start + 2]

    assert f(P.pack(dt=0.0, start=(0, 0, 3), v_max=5)) == 2.0


@pytest.mark.parametrize("fields, match", [(("a", "a"), "declared twice"), ((("a", 0),), "width >= 1"),
                                           (("1a",), "identifier")])
def test_bad_layouts_are_refused(fields, match):
    with pytest.raises(ValueError, match=match):
        Layout(*fields)


def test_pack_names_missing_and_unknown_fields_and_bad_widths():
    with pytest.raises(TypeError, match=r"missing fields \['v_max'\], unknown fields \['vmax'\]"):
        P.pack(dt=0.1, start=(0, 0, 0), vmax=1)
    with pytest.raises(ValueError, match="'start' has width 3, got 2"):
        P.pack(dt=0.1, start=(0, 0), v_max=1)
