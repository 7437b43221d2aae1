"""The identifiability diagnosis (pymrecon.inference.identifiability): the linear algebra of
the width-scaled Jacobian and the trades it is written as."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from pymrecon.inference.identifiability import (
    describe_gene,
    format_change,
    format_number,
    identifiability,
    trade_sentence,
)

GENES8 = (
    "collision_x_m",
    "collision_y_m",
    "A.speed_kmh",
    "A.heading_deg",
    "A.part_m",
    "B.speed_kmh",
    "B.heading_deg",
    "B.part_m",
)
WIDTHS8 = np.array([4.0, 4.0, 120.0, 60.0, 2.0, 120.0, 60.0, 2.0])


def _with_null(physical: np.ndarray, widths: np.ndarray, n_obs: int, seed: int = 0) -> np.ndarray:
    """A Jacobian (n_obs, n) whose only null direction is ``physical`` (in physical units)."""
    rng = np.random.default_rng(seed)
    v = physical / widths
    v = v / np.linalg.norm(v)
    scaled = rng.normal(size=(n_obs, len(widths))) * 20.0
    scaled = scaled @ (np.eye(len(widths)) - np.outer(v, v))
    return scaled / widths


def _moves(jacobian: np.ndarray, weak: dict, genes, widths) -> float:
    """How many noise sigmas moving along a weak direction across the search range costs."""
    v = np.array([weak["scaled_direction"][g] for g in genes])
    return float(np.linalg.norm(jacobian @ (v * np.asarray(widths))))


def _plain_json(value) -> None:
    """Only the types json writes as they are (no numpy scalars)."""
    if isinstance(value, dict):
        for k, v in value.items():
            assert type(k) is str
            _plain_json(v)
    elif isinstance(value, list):
        for v in value:
            _plain_json(v)
    else:
        assert type(value) in (str, int, float, bool), (value, type(value))


# --- an exact null direction: the residuals depend on speed_A - 2 speed_B only -------------


GENES4 = ("collision_x_m", "A.speed_kmh", "B.speed_kmh", "A.heading_deg")


def _speed_difference_jacobian() -> np.ndarray:
    # Residuals: the place, the speed difference vA - 2 vB (in three observations), the heading.
    return np.array(
        [
            [2.0, 0.0, 0.0, 0.0],
            [0.0, 0.5, -1.0, 0.0],
            [0.0, 0.2, -0.4, 0.0],
            [0.3, -0.1, 0.2, 0.0],
            [0.0, 0.0, 0.0, 0.8],
            [1.0, 0.0, 0.0, 0.1],
        ]
    )


def test_an_exact_null_direction_is_the_trade_of_the_two_speeds():
    j = _speed_difference_jacobian()
    widths = np.array([10.0, 100.0, 100.0, 90.0])
    r = identifiability(j, GENES4, widths)
    assert r["rank"] == 3
    assert r["observations"] == 6
    assert len(r["weak"]) == 1
    weak = r["weak"][0]
    assert weak["singular_value"] == pytest.approx(0.0, abs=1e-12)
    assert weak["reference"] == "A.speed_kmh"
    d = weak["direction"]
    assert d["A.speed_kmh"] == 1.0
    assert d["B.speed_kmh"] == pytest.approx(0.5, rel=1e-12)
    assert d["collision_x_m"] == pytest.approx(0.0, abs=1e-12)
    assert d["A.heading_deg"] == pytest.approx(0.0, abs=1e-12)
    assert weak["trade"] == "+1 km/h of A's speed is traded against +0.5 km/h of B's speed"
    assert weak["genes"] == ["A.speed_kmh", "B.speed_kmh"]
    # The direction really is null: the residuals do not move along it.
    physical = np.array([d[g] for g in GENES4])
    assert np.abs(j @ physical).max() < 1e-12
    assert r["weakest_pair"] == ["A.speed_kmh", "B.speed_kmh"]
    assert r["text"][0].startswith("Weak direction 1 (s = 0): +1 km/h of A's speed is traded")
    assert r["text"][-1].startswith("The evidence determines 3 of 4 directions of the search; 1 is")


def test_the_reference_is_the_speed_with_the_largest_scaled_component():
    # Same null direction (dA = 2 dB) but B's search range is narrow: in width-scaled space
    # B's component (1/50) exceeds A's (2/400), and A's is still above 10 %: B is the
    # reference and A moves 2 km/h per km/h of B.
    j = _speed_difference_jacobian()
    widths = np.array([10.0, 400.0, 50.0, 90.0])
    weak = identifiability(j, GENES4, widths)["weak"][0]
    assert weak["reference"] == "B.speed_kmh"
    assert weak["direction"]["A.speed_kmh"] == pytest.approx(2.0, rel=1e-12)
    assert weak["trade"] == "+1 km/h of B's speed is traded against +2 km/h of A's speed"


def test_a_speed_below_ten_percent_is_not_the_reference():
    # Null direction: +1 deg of heading with +0.01 km/h of A's speed; scaled by the widths
    # (90 deg, 100 km/h) the speed's component is 0.01/100 against 1/90: about 0.9 %,
    # below 10 % (so the heading is the reference) and below 5 % (so it is not listed).
    genes = ("A.speed_kmh", "A.heading_deg", "collision_x_m")
    widths = np.array([100.0, 90.0, 10.0])
    j = _with_null(np.array([0.01, 1.0, 0.0]), widths, n_obs=5)
    weak = identifiability(j, genes, widths)["weak"][0]
    assert weak["reference"] == "A.heading_deg"
    assert weak["direction"]["A.speed_kmh"] == pytest.approx(0.01, rel=1e-9)
    assert weak["trade"] == "+1 deg of A's heading is traded against no other gene"
    # With the speed at 20 % of the heading's scaled component, the speed is the reference.
    j = _with_null(np.array([0.2 * 100.0 / 90.0, 1.0, 0.0]), widths, n_obs=5)
    weak = identifiability(j, genes, widths)["weak"][0]
    assert weak["reference"] == "A.speed_kmh"
    assert weak["direction"]["A.heading_deg"] == pytest.approx(4.5, rel=1e-9)
    assert weak["trade"] == "+1 km/h of A's speed is traded against +4.5 deg of A's heading"


def test_the_trade_of_an_eight_gene_null_direction_reads_its_numbers():
    physical = np.array([-0.27, 0.0, 1.0, 2.2, 0.0, -0.6, 0.0, 0.0])
    j = _with_null(physical, WIDTHS8, n_obs=10)
    r = identifiability(j, GENES8, WIDTHS8)
    assert r["rank"] == 7
    weak = r["weak"][0]
    got = np.array([weak["direction"][g] for g in GENES8])
    np.testing.assert_allclose(got, physical, atol=1e-10)
    # Largest width-scaled components first: x (0.27/4), heading (2.2/60), B (0.6/120).
    assert weak["trade"] == (
        "+1 km/h of A's speed is traded against -0.27 m of the collision place's x, "
        "+2.2 deg of A's heading and -0.6 km/h of B's speed"
    )
    # Every number in the sentence is a component of the direction, to 2 digits.
    numbers = [float(x) for x in re.findall(r"[+-]\d+(?:\.\d+)?", weak["trade"])]
    assert numbers == [1.0, -0.27, 2.2, -0.6]


# --- the singular values -------------------------------------------------------------------


def _rank6_jacobian(seed: int = 3) -> np.ndarray:
    """10 observations, 8 genes, singular values 60 ... 1.8 and two weak: 0.4 and 0.05."""
    rng = np.random.default_rng(seed)
    v, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    u, _ = np.linalg.qr(rng.normal(size=(10, 10)))
    s = np.array([60.0, 35.0, 22.0, 9.0, 4.0, 1.8, 0.4, 0.05])
    return (u[:, :8] * s) @ v.T / WIDTHS8


def test_singular_values_are_those_of_the_width_scaled_jacobian():
    j = _rank6_jacobian()
    r = identifiability(j, GENES8, WIDTHS8)
    expected = np.linalg.svd(j * WIDTHS8, compute_uv=False)
    np.testing.assert_allclose(r["singular_values"], expected, rtol=1e-10)
    np.testing.assert_allclose(
        r["singular_values"], [60.0, 35.0, 22.0, 9.0, 4.0, 1.8, 0.4, 0.05], rtol=1e-9
    )
    assert r["rank"] == 6
    assert [w["singular_value"] for w in r["weak"]] == pytest.approx([0.05, 0.4], rel=1e-9)
    # Each weak direction costs exactly its singular value across the search range ...
    for weak in r["weak"]:
        assert _moves(j, weak, GENES8, WIDTHS8) == pytest.approx(weak["singular_value"], rel=1e-8)
        # ... and its physical direction is the scaled one times the widths, reference +1.
        v = np.array([weak["scaled_direction"][g] for g in GENES8])
        d = np.array([weak["direction"][g] for g in GENES8])
        ref = GENES8.index(weak["reference"])
        np.testing.assert_allclose(d, v * WIDTHS8 / (v[ref] * WIDTHS8[ref]), rtol=1e-12)
        assert np.linalg.norm(v) == pytest.approx(1.0)
    assert r["text"][-1] == (
        "The evidence determines 6 of 8 directions of the search; 2 are weak: along them the "
        "predicted evidence changes by less than one noise sigma across the whole search range, so "
        "the bounds and the priors, not the evidence, decide them."
    )
    assert len(r["text"]) == 3


def test_singular_values_do_not_depend_on_the_order_of_the_observations():
    j = _rank6_jacobian()
    r = identifiability(j, GENES8, WIDTHS8)
    perm = np.random.default_rng(1).permutation(j.shape[0])
    q = identifiability(j[perm], GENES8, WIDTHS8)
    np.testing.assert_allclose(q["singular_values"], r["singular_values"], rtol=1e-10)
    assert q["rank"] == r["rank"]
    for a, b in zip(q["weak"], r["weak"], strict=True):
        assert a["reference"] == b["reference"]
        for g in GENES8:
            assert a["direction"][g] == pytest.approx(b["direction"][g], rel=1e-7, abs=1e-9)


def test_the_units_of_a_gene_do_not_change_the_singular_values():
    # Writing A's heading in tenths of its unit: the width x10, the column /10.
    j = _rank6_jacobian()
    r = identifiability(j, GENES8, WIDTHS8)
    k = GENES8.index("A.heading_deg")
    j2 = j.copy()
    j2[:, k] /= 10.0
    w2 = WIDTHS8.copy()
    w2[k] *= 10.0
    q = identifiability(j2, GENES8, w2)
    np.testing.assert_allclose(q["singular_values"], r["singular_values"], rtol=1e-10)
    assert q["rank"] == r["rank"]
    # The weak directions are the same, their heading component 10 times larger.
    for a, b in zip(q["weak"], r["weak"], strict=True):
        for g in GENES8:
            scale = 10.0 if g == "A.heading_deg" else 1.0
            assert a["direction"][g] == pytest.approx(scale * b["direction"][g], rel=1e-7)
    # Without the width scaling it would not be so: the raw matrices' values differ.
    raw = np.linalg.svd(j, compute_uv=False)
    raw2 = np.linalg.svd(j2, compute_uv=False)
    assert not np.allclose(raw, raw2, rtol=1e-3)


def test_more_genes_than_observations_leaves_zero_singular_values_weak():
    rng = np.random.default_rng(7)
    j = rng.normal(size=(3, 8)) * 5.0 / WIDTHS8 * 10.0
    r = identifiability(j, GENES8, WIDTHS8)
    s = np.array(r["singular_values"])
    assert s.shape == (8,)
    np.testing.assert_allclose(s[:3], np.linalg.svd(j * WIDTHS8, compute_uv=False), rtol=1e-10)
    assert (s[:3] > 1.0).all()
    assert (s[3:] == 0.0).all()
    assert r["rank"] == 3
    zero = [w for w in r["weak"] if w["singular_value"] == 0.0]
    assert len(zero) == 5 == len(r["weak"])
    # They are null directions and together span the whole null space.
    vs = np.array([[w["scaled_direction"][g] for g in GENES8] for w in zero])
    assert np.abs((j * WIDTHS8) @ vs.T).max() < 1e-10
    assert np.linalg.matrix_rank(vs, tol=1e-8) == 5
    # In the readable basis each direction has a pivot gene the others leave alone.
    for i in range(5):
        others = np.delete(vs, i, axis=0)
        own = (np.abs(vs[i]) > 1e-6) & (np.abs(others).max(axis=0) < 1e-10)
        assert own.any(), vs
    assert "only 3 observations for 8 genes, so at least 5 directions" in r["text"][-1]
    assert r["text"][-1].startswith(
        "The evidence determines 3 of 8 directions of the search; 5 are"
    )


def test_weakest_pair_names_the_two_largest_scaled_components_of_the_weakest_direction():
    rng = np.random.default_rng(11)
    # Scaled space: the weakest direction is 0.8 B's heading - 0.6 the place's y (+ a little
    # A's speed); the next weakest involves other genes.
    weakest = np.zeros(8)
    weakest[GENES8.index("B.heading_deg")] = 0.8
    weakest[GENES8.index("collision_y_m")] = -0.6
    weakest[GENES8.index("A.speed_kmh")] = 0.05
    second = np.zeros(8)
    second[GENES8.index("A.part_m")] = 0.7
    second[GENES8.index("B.part_m")] = 0.7
    basis = np.column_stack([weakest, second, rng.normal(size=(8, 6))])
    v, _ = np.linalg.qr(basis)  # the first column stays along `weakest`
    s = np.array([0.01, 0.5, 50.0, 40.0, 30.0, 20.0, 10.0, 5.0])
    u, _ = np.linalg.qr(rng.normal(size=(12, 12)))
    j = (u[:, :8] * s) @ v.T / WIDTHS8
    r = identifiability(j, GENES8, WIDTHS8)
    assert r["rank"] == 6
    assert r["weak"][0]["singular_value"] == pytest.approx(0.01)
    assert r["weakest_pair"] == ["B.heading_deg", "collision_y_m"]
    assert r["weak"][1]["genes"][:2] in (["A.part_m", "B.part_m"], ["B.part_m", "A.part_m"])
    # B's heading is the largest component (no speed reaches 10 %): +1 deg against y.
    assert r["weak"][0]["reference"] == "B.heading_deg"
    y = r["weak"][0]["direction"]["collision_y_m"]
    assert y == pytest.approx(-0.6 / 0.8 * 4.0 / 60.0, rel=1e-6)


def test_a_direction_weak_only_relative_to_the_strongest_is_weak():
    genes = ("A.speed_kmh", "B.speed_kmh")
    widths = np.array([1.0, 1.0])
    j = np.diag([1.0e4, 5.0])  # 5 >= 1 sigma, but < 1e-3 * 1e4
    r = identifiability(j, genes, widths)
    assert r["rank"] == 1
    assert r["weak"][0]["singular_value"] == pytest.approx(5.0)
    assert r["weak"][0]["trade"] == "+1 km/h of B's speed is traded against no other gene"
    assert "thousandth" in r["text"][-1]
    # With a threshold above 5 sigmas the reason is the threshold itself.
    r = identifiability(np.diag([100.0, 5.0]), genes, widths, threshold=6.0)
    assert r["rank"] == 1
    assert "less than 6 noise sigmas" in r["text"][-1]
    assert "thousandth" not in r["text"][-1]
    r = identifiability(np.diag([100.0, 5.0]), genes, widths, threshold=4.0)
    assert r["rank"] == 2 and r["weak"] == []
    assert r["text"] == [
        "The evidence determines all 2 directions of the search: along each, the "
        "predicted evidence changes by at least 4 noise sigmas across the whole search range."
    ]
    # The least determined direction is still named for a plot.
    assert r["weakest_pair"] == ["B.speed_kmh", "A.speed_kmh"]


# --- degenerate inputs ---------------------------------------------------------------------


def test_a_zero_jacobian_is_weak_in_every_direction():
    r = identifiability(np.zeros((6, 8)), GENES8, WIDTHS8)
    assert r["rank"] == 0
    assert r["singular_values"] == [0.0] * 8
    assert len(r["weak"]) == 8
    assert sorted(w["reference"] for w in r["weak"]) == sorted(GENES8)
    assert all(w["trade"].endswith("is traded against no other gene") for w in r["weak"])
    assert r["text"][-1].startswith("The evidence determines 0 of 8 directions of the search; 8")
    json.dumps(r, allow_nan=False)


def test_one_gene():
    r = identifiability(np.array([[3.0], [4.0]]), ("A.speed_kmh",), [2.0])
    assert r["singular_values"] == pytest.approx([10.0])
    assert r["rank"] == 1 and r["weak"] == []
    assert r["weakest_pair"] == ["A.speed_kmh"]
    assert r["text"][0].startswith(
        "The evidence determines the one direction of the search: along it,"
    )
    r = identifiability(np.array([0.1, 0.2]), ("restitution",), [1.0])  # a 1-D column
    assert r["rank"] == 0
    assert r["weak"][0]["trade"] == "+1 of the restitution is traded against no other gene"
    assert r["weak"][0]["singular_value"] == pytest.approx(np.hypot(0.1, 0.2))
    assert "1 is weak: along it" in r["text"][-1]


def test_no_observations():
    r = identifiability(np.zeros((0, 3)), GENES4[:3], [1.0, 2.0, 3.0])
    assert r["rank"] == 0 and r["observations"] == 0
    assert r["singular_values"] == [0.0, 0.0, 0.0]
    assert len(r["weak"]) == 3


@pytest.mark.parametrize(
    "jacobian",
    [
        _speed_difference_jacobian(),
        np.zeros((2, 4)),
        np.random.default_rng(0).normal(size=(2, 4)),
        np.random.default_rng(0).normal(size=(9, 4)) * 1e-8,
    ],
)
def test_the_diagnosis_is_json_ready(jacobian):
    r = identifiability(jacobian, GENES4, [10.0, 100.0, 100.0, 90.0])
    _plain_json(r)
    text = json.dumps(r, allow_nan=False)
    assert json.loads(text) == r
    assert set(r) >= {"singular_values", "rank", "observations", "weak", "weakest_pair", "text"}
    assert not re.search(r"-0\.0\b(?!\d)", text)  # no negative zeros


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_jacobian_entries_are_named(bad):
    j = _speed_difference_jacobian()
    j[4, 2] = bad
    with pytest.raises(ValueError, match=r"non-finite.*observation 4 / B\.speed_kmh"):
        identifiability(j, GENES4, [10.0, 100.0, 100.0, 90.0])


def test_bad_inputs_are_refused():
    j = _speed_difference_jacobian()
    with pytest.raises(ValueError, match=r"A\.speed_kmh"):
        identifiability(j, GENES4, [10.0, 0.0, 100.0, 90.0])
    with pytest.raises(ValueError, match="widths"):
        identifiability(j, GENES4, [10.0, 100.0, 90.0])
    with pytest.raises(ValueError, match="shape"):
        identifiability(j[:, :3], GENES4, [10.0, 100.0, 100.0, 90.0])
    with pytest.raises(ValueError, match="threshold"):
        identifiability(j, GENES4, [10.0, 100.0, 100.0, 90.0], threshold=0.0)
    with pytest.raises(ValueError, match="unique"):
        identifiability(j, ("a", "a", "b", "c"), [1.0, 1.0, 1.0, 1.0])


# --- words ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("gene", "words"),
    [
        ("A.speed_kmh", "A's speed"),
        ("B.heading_deg", "B's heading"),
        ("A.part_m", "A's collided part (along its outline)"),
        ("collision_x_m", "the collision place's x"),
        ("collision_y_m", "the collision place's y"),
        ("restitution", "the restitution"),
        ("impulse_ratio", "the impulse ratio"),
        ("mu", "the road friction mu"),
        ("A.mass_kg", "A's mass"),
        ("van.x_m", "van's position x"),
        ("van.y_m", "van's position y"),
        ("A.sideslip_deg", "A's side-slip"),
        ("A.yaw_rate_degps", "A's yaw rate"),
        ("A.stiffness_a_npm", "A's crush stiffness A"),
        ("B.stiffness_b_npm2", "B's crush stiffness B"),
        ("my.car.speed_kmh", "my.car's speed"),
    ],
)
def test_describe_gene(gene, words):
    assert describe_gene(gene) == words


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (0.2718, "+0.27"),
        (-2.24, "-2.2"),
        (0.5, "+0.5"),
        (1.0, "+1"),
        (-1234.0, "-1200"),
        (9.96, "+10"),
        (0.0, "0"),
        (2.5e7, "+2.5e+07"),
    ],
)
def test_format_number(value, text):
    assert format_number(value) == text


def test_format_change_and_units_in_a_trade():
    assert format_change(0.27, "m") == "+0.27 m"
    assert format_change(-0.1, "") == "-0.1"
    genes = ("A.speed_kmh", "A.yaw_rate_degps", "A.stiffness_a_npm", "A.mass_kg", "impulse_ratio")
    widths = np.ones(5)
    direction = np.array([1.0, -0.5, 0.3, 0.2, 0.06])
    assert trade_sentence(genes, direction, widths) == (
        "+1 km/h of A's speed is traded against -0.5 deg/s of A's yaw rate, "
        "+0.3 N/m of A's crush stiffness A, +0.2 kg of A's mass and +0.06 of the impulse ratio"
    )
    # The sign and the length of the direction do not matter.
    assert trade_sentence(genes, -3.0 * direction, widths) == trade_sentence(
        genes, direction, widths
    )
    # A gene below 5 % of the largest scaled component is left out.
    direction[4] = 0.04
    assert "impulse ratio" not in trade_sentence(genes, direction, widths)
