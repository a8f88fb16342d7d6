"""The compiled kernel's own contracts: the slot layout, the baked-in codes, the bearing function, caching."""

from __future__ import annotations

import math
import pickle

import numba
import numpy as np
import pytest

from sim_server.core import kernel as K
from sim_server.core import terminal
from sim_server.core.state import SlotState


@numba.njit(cache=False, error_model="numpy")
def _bearings(y, x, ours, ref):
    for i in range(y.size):
        ours[i] = np.float32(K.atan2_bearing(np.float64(y[i]), np.float64(x[i])))
        ref[i] = np.float32(math.atan2(np.float64(y[i]), np.float64(x[i])))  # libm in double, then rounded


def test_bearing_atan2_is_the_correctly_rounded_float32_atan2() -> None:
    rng = np.random.default_rng(5)
    n = 1_000_000
    y = (rng.standard_normal(n) * 10.0 ** rng.integers(-6, 7, n)).astype(np.float32)
    x = (rng.standard_normal(n) * 10.0 ** rng.integers(-6, 7, n)).astype(np.float32)
    specials = np.array([[0.0, 0.0], [-0.0, 0.0], [0.0, -0.0], [-0.0, -0.0], [1.0, 0.0], [-1.0, -0.0],
                         [0.0, -3.0], [-0.0, -3.0], [5.0, 5.0], [-5.0, -5.0], [1e-30, 1e30]], dtype=np.float32)
    y[: len(specials)], x[: len(specials)] = specials[:, 0], specials[:, 1]
    ours, ref = np.empty(n, np.float32), np.empty(n, np.float32)
    _bearings(y, x, ours, ref)
    assert np.array_equal(ours.view(np.int32), ref.view(np.int32))  # same bits, signed zeros and pi included
    assert np.array_equal(ours[:4], np.float32([0.0, -0.0, math.pi, -math.pi]))


def test_every_field_is_a_view_of_its_matrix_row_and_survives_growth_and_pickling() -> None:
    st = SlotState(3, 8)
    assert np.shares_memory(st.x, st.f) and st.x.base is st.f and st.fail_t[0] == np.inf
    assert st.terminal.dtype == np.int8 and st.active.dtype == np.bool_ and st.flight[0] == -1
    st.x[1] = 5.0
    assert st.f[K.X, 1] == 5.0
    new = st.grow(2)
    assert list(new) == [3, 4] and st.x.shape == (5,) and st.x[1] == 5.0 and st.hy[4] == 1.0
    st.route_xy[4, 0] = (1.0, 2.0)
    copy = pickle.loads(pickle.dumps(st))
    copy.y[0] = 7.0
    assert copy.f[K.Y, 0] == 7.0 and copy.route_xy[4, 0, 1] == 2.0
    with pytest.raises(AttributeError, match="in place"):
        st.x = np.zeros(5)


def test_a_changed_code_in_its_home_module_stops_the_import(monkeypatch) -> None:
    monkeypatch.setattr(terminal, "OUT_OF_ENERGY", 9)
    with pytest.raises(ImportError, match="OUT_OF_ENERGY"):
        K._check_codes()


def test_without_a_writable_cache_the_kernels_compile_in_memory(monkeypatch) -> None:
    real = numba.njit

    def no_locator(*args, **kw):
        if kw.get("cache"):
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x.py'")
        return real(*args, **kw)

    monkeypatch.setattr(K.numba, "njit", no_locator)

    def twice(a):
        return 2 * a

    assert K.jit(twice)(21) == 42
