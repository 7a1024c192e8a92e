"""physics/libm.py: the C library's atan2 and hypot as ufuncs, bit for bit (the oracle: the C
library's own functions through ctypes; Python's math.hypot is CPython's own algorithm, not the C
library's), so the env's geometry is the same on every CPU."""

from __future__ import annotations

import ctypes
import ctypes.util
import math

import numpy as np

from soarbench.env import relative_state
from soarbench.physics import libm


def test_atan2_and_hypot_are_the_c_librarys_bit_for_bit():
    rng = np.random.default_rng(0)
    y, x = rng.normal(scale=300.0, size=(2, 20_000))
    edges = np.array([0.0, -0.0, 1e-300, -1e-300, 1e300, np.inf, -np.inf])
    y = np.concatenate([y, np.repeat(edges, edges.size)])
    x = np.concatenate([x, np.tile(edges, edges.size)])
    c = ctypes.CDLL(ctypes.util.find_library("m"))
    for name in ("atan2", "hypot"):
        getattr(c, name).restype = ctypes.c_double
        getattr(c, name).argtypes = (ctypes.c_double, ctypes.c_double)
    want_atan2 = np.array([c.atan2(a, b) for a, b in zip(y, x, strict=True)])
    want_hypot = np.array([c.hypot(a, b) for a, b in zip(y, x, strict=True)])
    assert np.array_equal(libm.atan2(y, x).view(np.int64), want_atan2.view(np.int64))
    assert np.array_equal(libm.hypot(y, x).view(np.int64), want_hypot.view(np.int64))


def test_relative_state_takes_the_bearing_from_the_c_library():
    """psi_therm of a state due south of the centre, heading north, is 0; one to the west,
    heading north, is +pi/2 (the centre lies to the east, clockwise); the bearing is the C
    library's atan2 of the offsets (math.atan2 calls it)."""
    centre = np.array([250.0, 250.0])
    states = np.zeros((3, 7))
    states[0, :2] = [250.0, 100.0]  # south of the centre, heading 0 (north)
    states[1, :2] = [100.0, 250.0]  # west of it
    states[2, :2] = [123.4, 321.0]
    states[:, 3] = 20.0
    rel = relative_state(states, centre)
    assert rel[0, 1] == 0.0 and rel[0, 0] == 150.0
    assert rel[1, 1] == math.pi / 2
    east, north = 250.0 - 123.4, 250.0 - 321.0
    assert rel[2, 1] == math.atan2(east, north) and rel[2, 0] == libm.hypot(east, north)
    assert np.all(rel[:, 2] == 20.0)
