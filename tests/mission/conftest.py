from __future__ import annotations

import pytest

from habc_mission.planning.exact import shortest_path
from habc_mission.scenario import bundled_scenarios, load_scenario

from .cases import make_plan


@pytest.fixture(scope="module")
def paper():
    return load_scenario(bundled_scenarios()["paper"])


@pytest.fixture(scope="module")
def paper_plan(paper):
    case = paper.case("case1")
    return make_plan(shortest_path(paper, case, paper.margin_m), scenario="paper", case="case1",
                     margin=paper.margin_m)
