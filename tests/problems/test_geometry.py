"""Polygon geometry against closed forms."""

import math

import numpy as np
import pytest

from problems import geometry as geo


def test_square_and_rectangle_inertia():
    # uniform rectangle a x b about its centre: m (a^2 + b^2) / 12
    rect = [[0.08, 0.04], [-0.08, 0.04], [-0.08, -0.04], [0.08, -0.04]]
    assert geo.polar_inertia(rect, 1.2) == pytest.approx(1.2 * (0.16**2 + 0.08**2) / 12, rel=1e-12)
    sq = [[0.05, 0.05], [-0.05, 0.05], [-0.05, -0.05], [0.05, -0.05]]
    assert geo.polar_inertia(sq, 1.0) == pytest.approx(0.1**2 * 2 / 12, rel=1e-12)


def test_triangle_and_hexagon_inertia():
    s = 0.12  # equilateral triangle of side s about its centroid: m s^2 / 12
    r = s / math.sqrt(3)
    tri = [[r * math.cos(a), r * math.sin(a)] for a in np.radians([90, 210, 330])]
    assert geo.polar_inertia(tri, 0.8) == pytest.approx(0.8 * s**2 / 12, rel=1e-12)
    # regular hexagon of circumradius R: 5 m R^2 / 12
    hexa = [[0.06 * math.cos(a), 0.06 * math.sin(a)] for a in np.radians(range(0, 360, 60))]
    assert geo.polar_inertia(hexa, 1.0) == pytest.approx(5 * 0.06**2 / 12, rel=1e-12)
    assert np.allclose(geo.centroid(hexa), 0.0, atol=1e-15)


def test_default_loads_statically_consistent():
    r = 0.12 / math.sqrt(3)
    tri = np.array([[r * math.cos(a), r * math.sin(a)] for a in np.radians([90, 210, 330])])
    loads = geo.default_support_loads(tri, 0.8)
    assert np.allclose(loads, 0.8 * geo.GRAVITY / 3)  # a tripod's loads are unique
    pts = np.array([[0.08, 0.04], [-0.08, 0.04], [-0.08, -0.04], [0.08, -0.04], [0.0, 0.02]])
    loads = geo.default_support_loads(pts, 1.3)
    assert loads.sum() == pytest.approx(1.3 * geo.GRAVITY)
    assert np.allclose(loads @ pts, 0.0, atol=1e-12)  # centre of pressure at the centre of mass
    assert np.all(loads >= 0)


def test_default_loads_reject_com_outside_support():
    with pytest.raises(ValueError, match="outside"):
        geo.default_support_loads([[0.1, 0.0], [0.2, 0.1], [0.2, -0.1]], 1.0)


def test_signed_distance_and_convexity():
    sq = [[0.05, 0.05], [-0.05, 0.05], [-0.05, -0.05], [0.05, -0.05]]
    assert geo.point_polygon_signed_distance([0.1, 0.0], sq) == pytest.approx(0.05)
    assert geo.point_polygon_signed_distance([0.0, 0.0], sq) == pytest.approx(-0.05)
    assert geo.point_polygon_signed_distance([0.08, 0.09], sq) == pytest.approx(0.05)  # vertex region
    assert geo.is_strictly_convex_ccw(sq)
    assert not geo.is_strictly_convex_ccw(sq[::-1])
    star = [[math.cos(a), math.sin(a)] for a in np.radians([90, 234, 18, 162, 306])]
    assert not geo.is_strictly_convex_ccw(star)
