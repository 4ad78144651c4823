import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from manta.world.distance_field import DistanceField, DistanceFieldConfig, Grid
from manta.world.map import Map, MapUpdate, RiskRegion
from manta.world.primitives import Aabb, Box, Capsule, Cylinder, Sphere

BOUNDS = Aabb((0.0, -3.0, 0.0), (12.0, 3.0, 4.0))
VOXEL = 0.08


def _map() -> Map:
    return Map(
        BOUNDS,
        (
            Box("wall_a", (3.0, -1.0, 2.0), (0.3, 4.0, 4.0)),
            Box.from_yaw("wall_b", (6.0, 1.2, 1.5), (0.4, 2.5, 3.0), 0.4),
            Cylinder.from_axis("pipe", (8.0, -1.0, 2.0), (1.0, 0.5, 0.3), 0.25, 2.0),
            Capsule.from_axis("rail", (9.5, 1.5, 1.0), (0.0, 1.0, 0.0), 0.1, 1.2),
            Sphere("rock", (10.5, -1.5, 3.0), 0.6),
        ),
    )


@pytest.fixture(scope="module")
def field() -> DistanceField:
    return DistanceField.build(_map())


def test_grid_nodes_cover_the_bounds_at_the_voxel_size(field):
    g = field.grid
    assert g.voxel_size == VOXEL
    assert g.shape == (151, 76, 51)
    np.testing.assert_allclose(g.origin, BOUNDS.lo)
    np.testing.assert_allclose(g.upper, BOUNDS.hi, atol=1e-12)
    assert field.values.shape == g.shape


def test_field_is_within_one_voxel_of_the_analytic_distance_at_random_points(field):
    rng = np.random.default_rng(3)
    pts = rng.uniform(BOUNDS.lo, BOUNDS.hi, size=(50000, 3))
    exact = np.minimum(_map().signed_distance(pts), field.config.truncation)
    err = np.abs(field.value(pts) - exact)
    assert err.max() < VOXEL
    assert np.median(err) < 0.005


def test_field_is_exact_at_the_nodes(field):
    gx, gy, gz = np.meshgrid(*field.grid.axes(), indexing="ij")
    nodes = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    exact = np.minimum(_map().signed_distance(nodes), field.config.truncation)
    assert np.max(np.abs(field.value(nodes) - exact)) < 1e-12


def test_field_and_gradient_are_exact_near_a_flat_face_away_from_edges(field):
    # In front of wall_a's -x face the distance is linear, so trilinear is exact.
    rng = np.random.default_rng(4)
    pts = np.column_stack(
        [rng.uniform(2.3, 2.8, 2000), rng.uniform(-2.0, 0.0, 2000), rng.uniform(1.0, 3.0, 2000)]
    )
    d, g = field.value_and_gradient(pts)
    np.testing.assert_allclose(d, 2.85 - pts[:, 0], atol=1e-12)
    np.testing.assert_allclose(g, np.tile([-1.0, 0.0, 0.0], (2000, 1)), atol=1e-9)


def test_gradient_matches_finite_differences_inside_cells(field):
    rng = np.random.default_rng(5)
    cells = rng.integers(0, np.asarray(field.grid.shape) - 1, size=(3000, 3))
    # Keep off cell faces, where the trilinear interpolant has kinks.
    pts = field.grid.origin + VOXEL * (cells + rng.uniform(0.1, 0.9, size=(3000, 3)))
    _, grad = field.value_and_gradient(pts)
    step = 1e-5
    fd = np.empty_like(grad)
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        fd[:, k] = (field.value(pts + e) - field.value(pts - e)) / (2 * step)
    np.testing.assert_allclose(grad, fd, atol=1e-6)


def test_gradient_is_a_unit_normal_away_from_kinks(field):
    rng = np.random.default_rng(6)
    pts = rng.uniform(BOUNDS.lo, BOUNDS.hi, size=(20000, 3))
    d, grad = field.value_and_gradient(pts)
    norm = np.linalg.norm(grad, axis=1)
    free = (d > 0.15) & (d < 0.8)
    # Most free points see one nearest feature; ridges and corners make the rest.
    assert np.mean(np.abs(norm[free] - 1.0) < 0.05) > 0.9


def test_value_matches_scipy_map_coordinates(field):
    rng = np.random.default_rng(7)
    pts = rng.uniform(BOUNDS.lo, BOUNDS.hi, size=(100000, 3))
    ref = map_coordinates(field.values, ((pts - field.grid.origin) / VOXEL).T, order=1)
    assert np.max(np.abs(field.value(pts) - ref)) < 1e-12
    v, _ = field.value_and_gradient(pts)
    assert np.array_equal(v, field.value(pts))


def test_outside_the_bounds_is_occupied(field):
    outside = np.array(
        [[-0.01, 0.0, 2.0], [12.5, 0.0, 2.0], [6.0, 3.2, 2.0], [6.0, 0.0, -1.0], [20, 9, 9]]
    )
    d, g = field.value_and_gradient(outside)
    assert np.all(d < 0.0)
    np.testing.assert_allclose(d[:4], [-0.01, -0.5, -0.2, -1.0], atol=1e-12)
    # The gradient points back into the workspace.
    np.testing.assert_allclose(g[0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(g[3], [0, 0, 1], atol=1e-12)
    # Just inside the boundary the field is small and positive.
    inside = field.value(np.array([[6.0, 2.9, 2.0]]))
    assert 0.0 < inside[0] < 0.11


def test_values_are_truncated_from_above():
    cfg = DistanceFieldConfig(truncation=0.5)
    f = DistanceField.build(_map(), cfg)
    assert f.values.max() == pytest.approx(0.5)
    free_exact = _map().signed_distance(np.array([[1.5, 0.0, 2.0]]))[0]
    assert free_exact > 0.5 and f.value(np.array([[1.5, 0.0, 2.0]]))[0] == 0.5


def test_incremental_add_equals_full_rebuild(field):
    new_map, affected = field.map.apply(
        MapUpdate(add=(Box.from_yaw("crate", (4.5, 0.5, 1.0), (0.6, 0.4, 0.5), 0.7),))
    )
    updated = field.update(new_map, affected)
    rebuilt = DistanceField.build(new_map)
    assert np.array_equal(updated.values, rebuilt.values)
    assert not np.array_equal(updated.values, field.values)
    assert updated.map.version == 1


def test_incremental_remove_and_replace_equal_full_rebuild(field):
    for update in (
        MapUpdate(remove=("wall_b",)),
        MapUpdate(remove=("rock",), add=(Sphere("rock", (10.0, 1.0, 1.0), 0.5),)),
        MapUpdate(
            remove=("pipe", "rail"), add=(Capsule("bar", (2.0, 2.0, 3.5), radius=0.2, length=1.0),)
        ),
    ):
        new_map, affected = field.map.apply(update)
        assert np.array_equal(
            field.update(new_map, affected).values, DistanceField.build(new_map).values
        )


def test_incremental_update_recomputes_only_the_affected_region(field):
    new_map, affected = field.map.apply(MapUpdate(add=(Sphere("probe", (1.0, 0.0, 2.0), 0.3),)))
    # An affected box far from the change leaves the change out: proof the update is local.
    wrong = field.update(new_map, Aabb((11.0, 2.0, 3.0), (11.5, 2.5, 3.5)))
    assert not np.array_equal(wrong.values, DistanceField.build(new_map).values)
    right = field.update(new_map, affected)
    region = field.grid.index_range(affected.dilate(1.0 + VOXEL))
    mask = np.ones(field.grid.shape, bool)
    mask[region] = False
    assert np.array_equal(right.values[mask], field.values[mask])


def test_update_with_changed_bounds_rebuilds(field):
    grown = Map(Aabb((0.0, -3.0, 0.0), (12.0, 3.0, 5.0)), field.map.primitives, 1)
    assert field.update(grown, None).grid.shape == (151, 76, 64)


def test_conservative_field_adds_mu_and_subtracts_beta_sigma():
    m = _map()
    grid = DistanceField.grid_for(m)
    rng = np.random.default_rng(8)
    mu = rng.normal(0, 0.01, grid.shape)
    sigma = rng.uniform(0, 0.05, grid.shape)
    cfg = DistanceFieldConfig(beta_sigma=2.0)
    f = DistanceField.build(m, cfg, mu=mu, sigma=sigma)
    np.testing.assert_allclose(f.values, f.d0 + mu - 2.0 * sigma, atol=1e-15)
    assert np.array_equal(DistanceField.build(m).values, f.d0)
    new_map, affected = m.apply(MapUpdate(add=(Sphere("s", (5.0, 2.0, 3.0), 0.4),)))
    assert np.array_equal(
        f.update(new_map, affected).values,
        DistanceField.build(new_map, cfg, mu=mu, sigma=sigma).values,
    )


def test_bad_corrections_and_config_raise_value_error_naming_the_field():
    m = _map()
    with pytest.raises(ValueError, match="mu: shape"):
        DistanceField.build(m, mu=np.zeros((2, 2, 2)))
    shape = DistanceField.grid_for(m).shape
    with pytest.raises(ValueError, match="sigma: min"):
        DistanceField.build(m, sigma=-np.ones(shape))
    with pytest.raises(ValueError, match="voxel_size"):
        DistanceFieldConfig(voxel_size=0.0)
    with pytest.raises(ValueError, match="truncation"):
        DistanceFieldConfig(truncation=0.01)
    with pytest.raises(ValueError, match="beta_sigma"):
        DistanceFieldConfig(beta_sigma=-1.0)
    with pytest.raises(ValueError, match="points: shape"):
        DistanceField.build(m).value(np.zeros((4, 2)))


def test_grid_for_bounds_not_a_multiple_of_the_voxel_covers_them():
    g = Grid.for_bounds(Aabb((0, 0, 0), (1.0, 0.5, 0.3)), VOXEL)
    assert np.all(g.upper >= np.array([1.0, 0.5, 0.3]) - 1e-12)
    assert np.all(g.upper - VOXEL < np.array([1.0, 0.5, 0.3]))


def test_a_risk_region_lowers_the_conservative_field_by_beta_sigma_inside_it(field):
    risk = RiskRegion("silt", (4.0, -1.0, 1.0), (5.0, 1.0, 3.0), 0.3)
    new_map, affected = field.map.apply(MapUpdate(add_risks=(risk,)))
    risky = DistanceField.build(new_map)
    inside = np.array([[4.5, 0.0, 2.0], [4.2, 0.5, 1.5]])
    outside = np.array([[8.0, 0.0, 2.0]])
    assert np.allclose(risky.value(inside), field.value(inside) - 0.3)
    assert np.allclose(risky.value(outside), field.value(outside))
    assert np.allclose(risky.risk(inside), 0.3) and risky.risk(outside)[0] == 0.0


def test_incremental_risk_updates_equal_full_rebuilds(field):
    risk = RiskRegion("silt", (4.0, -1.0, 1.0), (5.0, 1.0, 3.0), 0.3)
    current = field
    for update in (
        MapUpdate(add_risks=(risk,)),
        MapUpdate(add_risks=(RiskRegion("cloud", (1.0, 1.0, 0.5), (2.0, 2.0, 1.5), 0.1),)),
        MapUpdate(remove_risks=("silt",)),
        MapUpdate(remove_risks=("cloud",)),
    ):
        new_map, affected = current.map.apply(update)
        current = current.update(new_map, affected)
        rebuilt = DistanceField.build(new_map)
        assert np.array_equal(current.values, rebuilt.values)
    assert current.sigma is None and np.array_equal(current.values, field.values)
