"""frames: geodesy round trips and the scaling of a map."""
from __future__ import annotations

import numpy as np
import pytest

from habc_mission.frames import deg_to_e7, e7_to_local, geodetic_to_local, local_to_geodetic, scale_scenario
from habc_mission.scenario import Origin, bundled_scenarios, load_scenario

CMAC = Origin(-35.363261, 149.165230, 584.0)


@pytest.fixture(scope="module")
def paper():
    return load_scenario(bundled_scenarios()["paper"])


@pytest.mark.parametrize("origin", [CMAC, Origin(47.397742, 8.545594, 488.0), Origin(69.65, 18.95, 10.0)])
@pytest.mark.parametrize("extent_m", [14.0, 1400.0])
def test_degE7_round_trip_within_1_cm_across_the_map(origin, extent_m):
    x, y = np.meshgrid(np.linspace(-extent_m, extent_m, 41), np.linspace(-extent_m, extent_m, 37))
    lat_e7, lon_e7 = deg_to_e7(local_to_geodetic(x, y, origin)[0]), deg_to_e7(local_to_geodetic(x, y, origin)[1])
    assert lat_e7.dtype == np.int64 and lat_e7.shape == x.shape
    back_x, back_y = e7_to_local(lat_e7, lon_e7, origin)
    error = np.hypot(back_x - x, back_y - y)
    assert error.max() < 0.01
    assert back_x == pytest.approx(x, abs=0.01) and back_y == pytest.approx(y, abs=0.01)


def test_float_geodesy_round_trip_is_exact_to_the_micrometre():
    x, y = np.array([0.0, 3.5, -2.25, 11.0]), np.array([0.0, -6.0, 7.5, 8.0])
    _, _, h = local_to_geodetic(x, y, CMAC, alt_m=2.0)
    assert h == pytest.approx(CMAC.alt_m + 2.0, abs=1e-3)
    lat, lon, _ = local_to_geodetic(x, y, CMAC)
    bx, by = geodetic_to_local(lat, lon, CMAC)
    assert bx == pytest.approx(x, abs=1e-6) and by == pytest.approx(y, abs=1e-6)


def test_origin_maps_to_itself_and_north_is_north():
    lat, lon, _ = local_to_geodetic(0.0, 0.0, CMAC)
    assert float(lat) == pytest.approx(CMAC.lat_deg, abs=1e-12)
    assert float(lon) == pytest.approx(CMAC.lon_deg, abs=1e-12)
    lat_n, lon_n, _ = local_to_geodetic(0.0, 100.0, CMAC)
    assert float(lat_n) > CMAC.lat_deg and float(lon_n) == pytest.approx(CMAC.lon_deg, abs=1e-9)
    lat_e, lon_e, _ = local_to_geodetic(100.0, 0.0, CMAC)
    assert float(lon_e) > CMAC.lon_deg


def test_scale_scenario_scales_every_shape(paper):
    big = scale_scenario(paper, 3.0)
    for small, large in zip(paper.obstacles, big.obstacles):
        assert large.geometry.area == pytest.approx(9 * small.geometry.area)
    assert big.margin_m == pytest.approx(3 * paper.margin_m)
    assert big.case("case1").start == pytest.approx(tuple(3 * v for v in paper.case("case1").start))
