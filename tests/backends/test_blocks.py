"""Compact C (symbolic.backends.blocks): an arm's shared program is emitted once per model, and the plan that
groups it is consistent (every block is needed by every function that calls it, in dependency order)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from symbolic import catalog
from symbolic.backends.blocks import lower_blocked, plan_blocks
from symbolic.derive.functions import derivation_and_functions

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["arm2_elastic", "panda_saft"])
def test_each_shared_program_definition_is_written_once_in_the_models_c(name):
    """Every definition of the arm's program (t_...) that two or more functions need is assigned once in the
    committed C, in its block (the emission before blocks wrote each in every function that needed it). Only
    definitions that read a value bound differently per function (the twin's state: an argument of the law, computed
    in the PD regulator) are written once per such function, and they are few."""
    arm = catalog.get(name)
    _, specs = derivation_and_functions(arm)
    plan = plan_blocks(specs, {p.name for p in arm.params})
    text = (ROOT / "generated" / name / f"{name}.c").read_text()
    assigned = re.findall(r"^\s+(?:const double |ws->)(t_\w+) = ", text, flags=re.M)
    shared = {s.name for s in plan.owner}
    assert shared and all(assigned.count(s) == 1 for s in shared)
    repeated = {s for s in assigned if assigned.count(s) > 1}
    assert len(repeated) <= 0.02 * len(set(assigned)), sorted(repeated)


def test_the_plan_calls_what_each_function_needs_in_dependency_order():
    arm = catalog.get("arm3_elastic")
    _, specs = derivation_and_functions(arm)
    plan = plan_blocks(specs, {p.name for p in arm.params})
    assert plan is not None and len(plan.blocks) > 3
    for b in plan.blocks:
        assert all(j < b.index for j in b.reads)  # a block reads only blocks of strictly more users: earlier
        assert not set(b.provided) & set(plan.owner)
    users = {}
    for s in specs:
        if s.template is not None:
            continue
        blocked = lower_blocked(s, plan)
        done: set[int] = set()
        for kind, item in blocked.steps():
            if kind == "call":
                assert set(plan.blocks[item].reads) <= done, (s.name, item)
                done.add(item)
                users.setdefault(item, set()).add(s.name)
    assert all(len(u) >= 2 for u in users.values())  # a block is shared, else it would be the function's own
    assert set(users) == {b.index for b in plan.blocks}
