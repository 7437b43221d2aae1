"""Fuzz: mutated bundled scenarios are either refused in one line or accepted as a
Scenario (that writes back to the same TOML), and `pymrecon simulate --json` of them ends
with exit code 0 and strict JSON, or 2 and one line: never a traceback."""

from __future__ import annotations

import contextlib
import copy
import io
import math
import tomllib
from collections import Counter

import tomlkit
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pymrecon.cli import main
from pymrecon.errors import InputError
from pymrecon.io.scenario_file import load_scenario, scenario_from_dict, scenario_to_toml

from .conftest import SCENARIOS
from .test_scenario_file import assert_same_scenario
from .test_validation import strict_json

BASES = {p.stem: tomllib.loads(p.read_text()) for p in sorted(SCENARIOS.glob("*.toml"))}
#: Mutated scenarios in all; every accepted one and every REFUSED_SIMULATE_EVERY-th refused
#: one also goes through `pymrecon simulate --json`.
EXAMPLES = 600
REFUSED_SIMULATE_EVERY = 10

JUNK = [
    0,
    -1,
    1,
    0.0,
    -1.0,
    1e300,
    -1e300,
    1e-300,
    -1e-300,
    2**63,
    10**30,
    -(10**30),
    float("nan"),
    float("inf"),
    -float("inf"),
    "",
    "front",
    "A",
    True,
    [],
    [1.0],
    [1.0, 2.0, 3.0],
    [0.0, 0.0],
    [1e300, -1e300],
    ["x", 1.0],
    {},
    {"x": 1.0},
    {"low": 1.0, "high": 0.0},
    {"face": "rear", "offset_m": 5.0},
    {"face": "left", "offset_m": [-9.0, 9.0]},
]


def paths(node, prefix=()):
    """Every key path of a parsed TOML document, tables included."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield (*prefix, key)
            yield from paths(value, (*prefix, key))


PATHS = {name: sorted(paths(data)) for name, data in BASES.items()}


@st.composite
def mutated(draw):
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    steps = []
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS[name]))
        node = data
        for key in path[:-1]:
            if not isinstance(node, dict) or key not in node:
                break
            node = node[key]
        else:
            if not isinstance(node, dict):
                continue
            kind = draw(st.sampled_from(["delete", "junk", "junk", "scale", "add"]))
            leaf = path[-1]
            if kind == "delete":
                node.pop(leaf, None)
            elif kind == "junk":
                node[leaf] = draw(st.sampled_from(JUNK))
            elif kind == "scale" and isinstance(node.get(leaf), (int, float)):
                node[leaf] = node[leaf] * draw(st.sampled_from([-1, 0.5, 1.5, 3, 1e6]))
            elif kind == "add":
                node[draw(st.sampled_from(["C", "x", leaf + "_", "source"]))] = draw(
                    st.sampled_from(JUNK)
                )
            steps.append((kind, path))
    return name, data, steps


def check_one_line(error: InputError, source: str) -> None:
    text = str(error)
    assert text.startswith(f"{source}: ") and "\n" not in text, text


def test_mutated_scenarios_are_refused_in_one_line_or_accepted_and_simulate(tmp_path):
    tally: Counter[str] = Counter()

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(mutated())
    def run(case):
        name, data, _ = case
        tally["mutated"] += 1
        accepted = True
        try:
            scenario = scenario_from_dict(copy.deepcopy(data), "mutated.toml")
        except InputError as exc:
            check_one_line(exc, "mutated.toml")
            tally["refused"] += 1
            accepted = False
        else:
            tally["accepted"] += 1
            back = scenario_from_dict(tomllib.loads(scenario_to_toml(scenario)), "written.toml")
            assert_same_scenario(scenario, back)
        # the same through a file (TOML has nan and inf too)
        path = tmp_path / f"{name}.toml"
        try:
            path.write_text(tomlkit.dumps(data))
        except (TypeError, ValueError, tomlkit.exceptions.TOMLKitError):
            return  # not expressible as TOML
        try:
            load_scenario(path)
        except InputError as exc:
            check_one_line(exc, str(path))
        if not accepted and tally["refused"] % REFUSED_SIMULATE_EVERY:
            return
        tally["simulated"] += 1
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["simulate", str(path), "--json"])
        assert code in (0, 2), (code, err.getvalue())
        if code == 0:
            tally["simulate exit 0"] += 1
            data = strict_json(out.getvalue())
            for vehicle in data["vehicles"].values():
                assert -180 < vehicle["rest_pose"]["heading_deg"] <= 180
                moved = vehicle.get("post_impact", vehicle["pre_impact"])  # others: no impact
                assert math.isfinite(moved["speed_kmh"])
        else:
            tally["simulate exit 2"] += 1
            errors = [line for line in err.getvalue().splitlines() if "error" in line]
            assert len(errors) == 1 and errors[0].startswith("pymrecon: error: "), err.getvalue()
            assert out.getvalue() == ""

    run()
    print(f"fuzz: {dict(tally)}, tracebacks: 0")
    assert tally["mutated"] >= 500
    assert tally["accepted"] > 0 and tally["refused"] > 0
    assert tally["simulate exit 0"] > 0 and tally["simulate exit 2"] > 0
