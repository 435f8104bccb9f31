"""Compact C (symbolic.backends.blocks): an arm's shared program is emitted once per model, and the plan that
groups it is consistent (every block is needed by every function that calls it, in dependency order)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from symbolic import catalog
from symbolic.backends.blocks import lower_blocked, plan_blocks
from symbolic.derive.functions import derivation_and_functions

ROOT = Path(__file__).resolve().parents[2]


def _impls(text: str) -> dict[str, str]:
    """Each function's body in the model's C: name -> text of its static ..._impl."""
    heads = list(re.finditer(r"^static int (\w+)_impl\(", text, flags=re.M))
    return {m.group(1): text[m.start():text.index("\n}\n", m.start())] for m in heads}


@pytest.mark.parametrize("name", ["arm3_elastic", "panda_saft"])
def test_each_shared_program_definition_is_written_once_in_the_models_c(name):
    """Every definition of the arm's program (t_...) that two or more functions need is assigned once in the
    committed C, in its block (the emission before blocks wrote each in every function that needed it), outside
    the functions written out whole (c.FLAT_MAX_OPS: the small ones, which have their own copy of what they need).
    Only definitions that read a value bound differently per function (the twin's state: an argument of the law,
    computed in the PD regulator) are written once per such function, and they are few."""
    arm = catalog.get(name)
    _, specs = derivation_and_functions(arm)
    plan = plan_blocks(specs, {p.name for p in arm.params})
    text = (ROOT / "generated" / name / f"{name}.c").read_text()
    for body in _impls(text).values():
        if "_ws ws;" not in body:  # a flat function (or one without program): its own assignments, not counted
            text = text.replace(body, "")
    assigned = re.findall(r"^\s+(?:const double |ws->)(t_\w+) = ", text, flags=re.M)
    shared = {s.name for s in plan.owner}
    written = shared & set(assigned)
    assert len(written) > 0.5 * len(shared) and all(assigned.count(s) == 1 for s in written)
    repeated = {s for s in assigned if assigned.count(s) > 1}
    assert len(repeated) <= 0.02 * len(set(assigned)), sorted(repeated)


@pytest.mark.parametrize("name", ["arm2_elastic", "arm3_elastic", "panda_saft"])
def test_the_small_functions_are_written_out_whole_and_the_others_call_blocks(name):
    """A function that reads the arm's program is written out whole, without the workspace and without lanes,
    exactly where it has at most FLAT_MAX_OPS operations (the manifest's count); every larger one calls the blocks,
    and every emitted block has a caller. The two-link arm's functions are all that small: it has no blocks."""
    from symbolic.backends.c import FLAT_MAX_OPS

    folder = ROOT / "generated" / name
    text = (folder / f"{name}.c").read_text()
    ops = {k: v["ops"] for k, v in json.loads((folder / "manifest.json").read_text())["functions"].items()}
    bodies = _impls(text)
    flat = {f for f, body in bodies.items() if "_ws ws;" not in body and re.search(r"const double t_\w+ = ", body)}
    blocked = {f for f, body in bodies.items() if "_ws ws;" in body}
    assert "gravity_torque" in flat and all(ops[f] <= FLAT_MAX_OPS for f in flat), flat
    assert all(ops[f] > FLAT_MAX_OPS for f in blocked), blocked
    assert ("fbl" in blocked) == (ops["fbl"] > FLAT_MAX_OPS)
    assert not any(f"{f}_lane(" in text for f in flat)
    blocks = re.findall(rf"^(?:static|{name.upper()}_INLINE) void ({name}_block\d+)\(", text, flags=re.M)
    assert bool(blocks) == bool(blocked) and (name != "arm2_elastic" or not blocks)
    for b in blocks:
        assert any(f"{b}(p, &ws)" in bodies[f] for f in blocked), b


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
