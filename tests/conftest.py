from __future__ import annotations

from pathlib import Path

import pytest

from pymrecon.model.vehicle import Vehicle

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def make_car(**overrides: float) -> Vehicle:
    spec: dict = dict(
        mass_kg=1300.0,
        length_m=4.4,
        width_m=1.75,
        cm_to_front_axle_m=1.1,
        cm_to_rear_axle_m=1.5,
        front_track_m=1.5,
        rear_track_m=1.5,
    )
    rzz = overrides.pop("radius_of_gyration_m", 1.25)
    spec.update(overrides)
    return Vehicle.from_radius_of_gyration(rzz, **spec)


@pytest.fixture
def car() -> Vehicle:
    return make_car()


from hypothesis import settings as _hsettings  # noqa: E402

# CI runs are reproducible: the same examples every run.
_hsettings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
_hsettings.load_profile("ci")
